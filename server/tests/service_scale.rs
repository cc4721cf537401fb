//! A scaled world of 1 000 obstacles (`online.scale = 100`) resets and steps in every mode the
//! registry supports, its spec says how it is tiled, and its episode message says what the
//! episode cost by part (on the registry, then over real zenoh, where the publisher adds the
//! publications part).

mod common;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::*;
use envopt::service::registry::{Registry, WorldDefaults};
use envopt::service::request::{Publication, Scope};
use envopt::service::{Limits, ServeConfig};
use envopt_protocol::*;

const SCALED: &str = "[online]\nscale = 100\nmax_steps = 3\n";

fn episode_timing(publications: &[Publication]) -> Option<EpisodeTiming> {
    publications.iter().find_map(|p| match &p.frame.header.body {
        Body::Episode { timing, .. } => Some(timing.clone().expect("the episode message carries its timing")),
        _ => None,
    })
}

#[test]
fn a_world_of_1000_obstacles_resets_and_steps_in_every_mode() {
    for mode in [Mode::Centralized, Mode::Lockstep, Mode::Realtime] {
        let mut r = Registry::new("default", WorldDefaults::default(), Limits::default());
        let created = r.handle(
            &Scope::Namespace,
            requests::create("w", "online_continuous").with_config(SCALED).with_mode(mode).frame(),
        );
        let Body::Created { spec } = created.0.frame().unwrap().header.body else { panic!("{mode:?}: not created") };
        assert_eq!((spec.agents, spec.obstacles, spec.scale, spec.tile), (400, 1000, 100, Some([10.0, 10.0])));
        assert_eq!(spec.bounds, [0.0, 0.0, 1000.0, 10.0], "{mode:?}");
        assert_eq!((spec.observation.rows, spec.action.rows), (1000, 1000));
        let (reply, publications) = r.handle(&Scope::World("w".into()), requests::reset("w", 2));
        let reply = reply.frame().unwrap();
        assert_eq!(reply.array("observations").unwrap().shape, vec![1000, spec.observation.width], "{mode:?}");
        let observations =
            |p: &[Publication]| p.iter().filter(|p| matches!(p.frame.header.body, Body::Observation { .. })).count();
        let mut timing = None;
        for step in 0..3u64 {
            let publications = match mode {
                Mode::Centralized => {
                    let (reply, publications) =
                        r.handle(&Scope::World("w".into()), requests::step("w", 1, step, &vec![0.05f32; 2000], 2));
                    let outcomes = step_reply::outcomes(&reply.frame().unwrap()).expect("a step reply");
                    assert_eq!(outcomes[0].step, step + 1, "{mode:?}");
                    publications
                }
                // No worker answers: every obstacle gets the default (or its latest) action.
                _ => r.decentral_step("w", Instant::now()),
            };
            assert_eq!(r.worlds["w"].step_index(), step + 1, "{mode:?} step {step}");
            if mode != Mode::Centralized && step < 2 {
                assert_eq!(observations(&publications), 1000, "{mode:?}: one observation per obstacle");
            }
            timing = timing.or(episode_timing(&publications));
        }
        if mode != Mode::Centralized {
            assert_eq!(observations(&publications), 1000, "{mode:?}: published at the reset");
        }
        let t = timing.unwrap_or_else(|| panic!("{mode:?}: the episode ended after max_steps"));
        assert_eq!(t.steps, 3, "{mode:?}");
        assert!(t.reset_us > 0.0 && t.simulation_us > 0.0 && t.observations_us > 0.0, "{mode:?}: {t:?}");
        // No publisher here: nothing was put.
        assert_eq!((t.publications, t.publications_us), (0, 0.0), "{mode:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_episode_message_carries_every_part_of_a_realtime_episode() {
    let daemon = Daemon::start(ServeConfig::default()).await;
    let s = client(&daemon.endpoint).await;
    wait_for_daemon(&s, "default").await;
    // Counted in the callback: a channel nobody reads while the test waits would fill and
    // hold up zenoh (and the daemon, in this process).
    let received = Arc::new(AtomicU64::new(0));
    let counter = received.clone();
    let _obs = s
        .declare_subscriber("envopt/default/rt/obs/*")
        .callback(move |_| {
            counter.fetch_add(1, Ordering::Relaxed);
        })
        .await
        .unwrap();
    let episodes = s.declare_subscriber(keys::episode("default", "rt")).await.unwrap();
    let config = "[online]\nscale = 3\nmax_steps = 20\n";
    let create =
        requests::create("rt", "online_continuous").with_config(config).with_mode(Mode::Realtime).with_period_ms(5);
    request(&s, &keys::namespace_ctl("default"), &create.frame()).await;
    request(&s, &keys::world_ctl("default", "rt"), &requests::reset("rt", 9)).await;
    let sample =
        tokio::time::timeout(Duration::from_secs(10), episodes.recv_async()).await.expect("an episode").unwrap();
    let Body::Episode { summary, timing } = decode(&sample.payload().to_bytes()).unwrap().header.body else {
        panic!("not an episode")
    };
    let t = timing.expect("the daemon measures its episodes");
    assert_eq!((summary.steps, t.steps), (20, 20));
    // The reset and steps 1..19 publish one observation per obstacle (realtime ones may be
    // dropped under congestion, never on an idle loopback).
    assert_eq!(t.publications, 20 * 30, "{t:?}");
    assert!(t.publications_us > 0.0 && t.simulation_us > 0.0 && t.observations_us > 0.0, "{t:?}");
    assert!(received.load(Ordering::Relaxed) > 0, "the observations went out");
    daemon.stop().await;
}
