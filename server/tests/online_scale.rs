//! `online.scale = k`: k tiles of the base arena along x. Each agent starts and ends in its own
//! tile, obstacles keep their gap across tile borders, the config refuses what it cannot mean,
//! and the grids that make a step linear in m give exactly the brute-force results.

use envopt::scenarios::online_world::Tiling;
use envopt::scenarios::placement::{uniform_in, PlacedRects};
use envopt::scenarios::{Action, OnlineConfig, OnlineContinuous, RewardConfig, Scenario};
use envopt::sim::{Rect, SimError, Vec2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn scaled(scale: usize) -> OnlineConfig {
    OnlineConfig { scale, ..OnlineConfig::default() }
}

fn field_of(e: SimError) -> String {
    match e {
        SimError::Config { field, .. } => field,
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn every_agent_starts_and_ends_in_its_tile_and_obstacles_keep_their_gap_across_borders() {
    // A wide gap, so that a placement blind to the neighbouring tile would break it often.
    let (k, c) = (6, OnlineConfig { obstacles: 6, obstacle_gap: 0.5, ..scaled(6) });
    let tiling = Tiling::of(&c);
    assert_eq!((tiling.width, tiling.height), (10.0, 10.0));
    let mut border_pairs = 0;
    for seed in 0..16 {
        let mut s = OnlineContinuous::new(c.clone(), RewardConfig::default()).unwrap();
        s.reset(seed).unwrap();
        let w = s.world();
        assert_eq!((w.agents.len(), w.obstacles.len()), (k * c.agents, k * c.obstacles));
        assert_eq!(w.config.bounds, Rect::from_corners(Vec2::zeros(), Vec2::new(60.0, 10.0)));
        for (i, a) in w.agents.iter().enumerate() {
            let t = i / c.agents;
            assert!(
                tiling.shift(&c.start_region, t).rect().contains_disc(a.start, a.radius),
                "agent {i} starts in tile {t}"
            );
            assert!(
                tiling.shift(&c.goal_region, t).rect().contains_disc(a.goal, a.radius),
                "agent {i} ends in tile {t}"
            );
            for (k2, b) in w.agents[..i].iter().enumerate() {
                assert!((a.start - b.start).norm() >= 4.0 * a.radius, "seed {seed}: starts {k2} and {i}");
                assert!((a.goal - b.goal).norm() >= 4.0 * a.radius, "seed {seed}: goals {k2} and {i}");
            }
        }
        for (j, o) in w.obstacles.iter().enumerate() {
            let t = j / c.obstacles;
            assert!(tiling.shift(&c.obstacle_region, t).rect().contains_rect(&o.rect), "obstacle {j} in tile {t}");
            for (i, p) in w.obstacles[..j].iter().enumerate() {
                assert!(
                    !o.rect.aabb_near(&p.rect, c.obstacle_gap),
                    "seed {seed}: obstacles {i} and {j} closer than the gap"
                );
                // Pairs of neighbouring tiles that a border-blind placement could have overlapped.
                if i / c.obstacles != t && (o.rect.center.x - p.rect.center.x).abs() < 1.0 + c.obstacle_gap + 0.2 {
                    border_pairs += 1;
                }
            }
        }
    }
    assert!(border_pairs > 0, "some obstacles sat near a tile border, so the gap across it was exercised");
}

#[test]
fn scale_one_is_the_base_arena_and_scale_k_repeats_its_distribution() {
    // Tile 0 of a scaled world is drawn from the same stream, so its first tile's starts are
    // the base arena's starts (the stream then goes on with tile 1).
    let mut one = OnlineContinuous::new(scaled(1), RewardConfig::default()).unwrap();
    let mut three = OnlineContinuous::new(scaled(3), RewardConfig::default()).unwrap();
    one.reset(5).unwrap();
    three.reset(5).unwrap();
    let n = one.world().agents.len();
    let starts = |s: &OnlineContinuous| s.world().agents.iter().map(|a| a.start).collect::<Vec<_>>();
    assert_eq!(starts(&one), starts(&three)[..n]);
    assert_eq!(one.world().config.bounds, OnlineConfig::default().bounds.rect());
}

#[test]
fn scale_errors_name_the_field() {
    assert_eq!(field_of(scaled(0).validate().unwrap_err()), "online.scale");
    let too_many = OnlineConfig { obstacles: 1000, ..scaled(101) };
    assert_eq!(field_of(too_many.validate().unwrap_err()), "online.scale", "1000 × 101 obstacles > MAX_BODIES");
    assert!(OnlineConfig { obstacles: 1000, ..scaled(100) }.validate().is_ok());
    let fixed = OnlineConfig { starts: Some(vec![[2.0, 1.0]; 4]), ..scaled(2) };
    assert_eq!(field_of(fixed.validate().unwrap_err()), "online.scale");
    let wide = OnlineConfig {
        bounds: envopt::scenarios::placement::Region::new([0.0, 0.0], [1e5, 10.0]),
        start_region: envopt::scenarios::placement::Region::new([1.0, 0.0], [9.0, 2.0]),
        ..scaled(20)
    };
    assert_eq!(field_of(wide.validate().unwrap_err()), "online.scale", "bounds widened past MAX_COORDINATE");
    let toml = "[online]\nscale = 2\nstarts = [[2.0, 1.0], [4.0, 1.0], [6.0, 1.0], [8.0, 1.0]]\n";
    let e = envopt::scenarios::ScenarioConfig::from_toml(toml).and_then(|c| c.online.validate()).unwrap_err();
    assert_eq!(field_of(e), "online.scale");
}

/// Obstacle `j`'s neighbours as the pre-grid code found them: every body, sorted by distance,
/// ties by index.
fn brute_force(s: &OnlineContinuous, j: usize) -> (Vec<usize>, Vec<usize>) {
    let w = s.world();
    let c = w.obstacles[j].rect.center;
    let r_sq = s.config.communication_radius.powi(2);
    let sorted = |mut v: Vec<(f64, usize)>, max: usize| {
        v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        v.into_iter().take(max).map(|(_, i)| i).collect::<Vec<_>>()
    };
    let agents =
        w.agents.iter().enumerate().map(|(i, a)| ((a.position - c).norm_squared(), i)).filter(|&(d, _)| d <= r_sq);
    let obstacles = w
        .obstacles
        .iter()
        .enumerate()
        .filter(|&(k, _)| k != j)
        .map(|(k, o)| ((o.rect.center - c).norm_squared(), k))
        .filter(|&(d, _)| d <= r_sq);
    (
        sorted(agents.collect(), s.config.max_observed_agents),
        sorted(obstacles.collect(), s.config.max_observed_obstacles),
    )
}

#[test]
fn grid_observations_are_the_brute_force_ones_at_every_step() {
    // A larger radius and more slots than the default, so that lists are long and truncated.
    let c = OnlineConfig { communication_radius: 3.0, max_observed_obstacles: 5, max_observed_agents: 2, ..scaled(8) };
    let mut s = OnlineContinuous::new(c, RewardConfig::default()).unwrap();
    s.reset(3).unwrap();
    let m = s.world().obstacles.len();
    let (mut listed, mut agents_seen) = (0, 0);
    for step in 0..40 {
        for j in 0..m {
            let o = s.observe(j);
            let (agents, obstacles) = brute_force(&s, j);
            assert_eq!((&o.agent_ids, &o.obstacle_ids), (&agents, &obstacles), "step {step}, obstacle {j}");
            listed += obstacles.len();
            agents_seen += agents.len();
        }
        let v: Vec<Vec2> = (0..m)
            .map(|j| Vec2::new(0.1 * (j as f64 + step as f64 * 0.1).cos(), 0.1 * (j as f64 * 1.7).sin()))
            .collect();
        s.step(&Action::Velocities(v)).unwrap();
    }
    assert!(listed > 40 * m && agents_seen > 0, "the lists were long enough to test ({listed}, {agents_seen})");
}

#[test]
fn indexed_placement_is_the_exhaustive_placement() {
    // The pre-grid algorithm: every candidate tested against every rectangle placed.
    fn exhaustive(rng: &mut ChaCha8Rng, region: &Rect, count: usize, half: Vec2, gap: f64) -> Vec<Rect> {
        let inner = Rect::new(region.center, region.half_extents - half);
        let mut out: Vec<Rect> = Vec::new();
        while out.len() < count {
            let r = Rect::new(uniform_in(rng, &inner), half);
            if out.iter().all(|q| !r.aabb_near(q, gap)) {
                out.push(r);
            }
        }
        out
    }
    let region = Rect::from_corners(Vec2::new(-3.0, 2.0), Vec2::new(37.0, 12.0));
    for (seed, (half, gap, count)) in
        [(Vec2::new(0.5, 0.5), 0.1, 60), (Vec2::new(0.2, 0.9), 0.0, 80), (Vec2::new(1.0, 0.3), 0.7, 40)]
            .into_iter()
            .enumerate()
    {
        let mut a = ChaCha8Rng::seed_from_u64(seed as u64);
        let mut b = ChaCha8Rng::seed_from_u64(seed as u64);
        let mut placed = PlacedRects::new(half, gap);
        placed.add_in_region(&mut a, &region, count, &[], "test").unwrap();
        assert_eq!(placed.rects, exhaustive(&mut b, &region, count, half, gap), "seed {seed}");
    }
}
