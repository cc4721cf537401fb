//! The neighbour ids of a decentralized observation message name the obstacles in its rows'
//! obstacle slots: slot k's offset is the position of obstacle `neighbours[k]` relative to the
//! observer, and empty slots say `u32::MAX`.

use std::time::Instant;

use envopt::service::registry::{OnAction, Registry, WorldDefaults};
use envopt::service::request::Scope;
use envopt::service::Limits;
use envopt_protocol::{encode, requests, Array, Body, DType, Frame, Mode};

#[test]
fn neighbour_ids_name_the_obstacles_in_the_observation_slots() {
    let mut r = Registry::new("default", WorldDefaults::default(), Limits::default());
    let config = "[online]\nobstacles = 18\ncommunication_radius = 3.0\n";
    let created = r.handle(
        &Scope::Namespace,
        requests::create("w", "online_continuous").with_config(config).with_mode(Mode::Lockstep).frame(),
    );
    let Body::Created { spec } = created.0.frame().unwrap().header.body else { panic!("not created") };
    let (_, publications) = r.handle(&Scope::World("w".into()), requests::reset("w", 4));
    let (max_a, max_o) = (spec.max_observed_agents as usize, spec.max_observed_obstacles as usize);
    let centres: Vec<(f64, f64)> =
        r.worlds["w"].scenario.as_dyn().world().obstacles.iter().map(|o| (o.rect.center.x, o.rect.center.y)).collect();
    let mut seen = 0;
    let mut listed = 0;
    for p in publications.iter().filter(|p| matches!(p.frame.header.body, Body::Observation { .. })) {
        let Body::Observation { obstacle: j } = p.frame.header.body else { unreachable!() };
        let row = p.frame.array("observation").unwrap().to_f32().unwrap();
        let ids = p.frame.array("neighbours").unwrap();
        assert_eq!((ids.dtype, ids.shape.clone()), (DType::U32, vec![max_o as u32]));
        let ids: Vec<u32> = ids.data.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
        let slots = 6 + max_a * 9;
        let mask = &row[slots + max_o * 6..];
        for (k, &id) in ids.iter().enumerate() {
            assert_eq!(mask[k] == 1.0, id != u32::MAX, "obstacle {j} slot {k}: the mask and the id agree");
            if id == u32::MAX {
                continue;
            }
            let (dx, dy) = (row[slots + 6 * k], row[slots + 6 * k + 1]);
            let (cx, cy) = centres[j as usize];
            let (nx, ny) = centres[id as usize];
            assert_eq!((dx, dy), ((nx - cx) as f32, (ny - cy) as f32), "obstacle {j} slot {k} is obstacle {id}");
            listed += 1;
        }
        seen += 1;
    }
    assert_eq!(seen, 18, "one observation message per obstacle");
    assert!(listed > 18, "the layout has neighbours to check ({listed} listed)");
}

fn u32s(p: &envopt::service::request::Publication, name: &str) -> Vec<u32> {
    let a = p.frame.array(name).unwrap();
    assert_eq!(a.dtype, DType::U32, "{name}");
    a.data.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect()
}

/// Each obstacle's `listeners` is exactly the set of obstacles whose `neighbours` list it
/// (padding excluded), sorted, at every step while the obstacles move: its worker sends its round
/// messages to those workers and no others.
#[test]
fn listeners_are_the_inverse_of_the_neighbours_at_every_step() {
    let m = 18;
    let mut r = Registry::new("default", WorldDefaults::default(), Limits::default());
    let config = format!("[online]\nobstacles = {m}\ncommunication_radius = 3.0\n");
    r.handle(
        &Scope::Namespace,
        requests::create("w", "online_continuous").with_config(&config).with_mode(Mode::Lockstep).frame(),
    );
    let (_, mut publications) = r.handle(&Scope::World("w".into()), requests::reset("w", 4));
    let centres = |r: &Registry| -> Vec<(f64, f64)> {
        r.worlds["w"].scenario.as_dyn().world().obstacles.iter().map(|o| (o.rect.center.x, o.rect.center.y)).collect()
    };
    let (first, mut relations, mut listed) = (centres(&r), std::collections::BTreeSet::new(), 0);
    for step in 0..30u64 {
        let obs: Vec<_> =
            publications.iter().filter(|p| matches!(p.frame.header.body, Body::Observation { .. })).collect();
        assert_eq!(obs.len(), m, "step {step}: one observation per obstacle");
        let mut inverse = vec![Vec::new(); m];
        for (i, p) in obs.iter().enumerate() {
            assert_eq!(p.frame.header.body, Body::Observation { obstacle: i as u32 });
            for j in u32s(p, "neighbours").into_iter().filter(|&j| j != u32::MAX) {
                inverse[j as usize].push(i as u32);
                listed += 1;
            }
        }
        for (j, p) in obs.iter().enumerate() {
            assert_eq!(u32s(p, "listeners"), inverse[j], "step {step}: obstacle {j}'s listeners");
        }
        relations.insert(inverse);
        let episode = obs[0].frame.header.episode;
        // Everyone drives in its own direction, so that the neighbourhoods change.
        for j in 0..m {
            let angle = j as f32 * 2.0;
            let f = Frame::new("w", episode, step, Body::Action { obstacle: j as u32 }).with(Array::f32(
                "action",
                &[2],
                &[0.1 * angle.cos(), 0.1 * angle.sin()],
            ));
            match r.on_action("w", &j.to_string(), &encode(&f)) {
                OnAction::Ready => publications = r.decentral_step("w", Instant::now()),
                OnAction::Publish(p) => assert!(p.is_empty(), "step {step}: obstacle {j}'s action refused: {p:?}"),
            }
        }
    }
    assert!(listed > m, "the layout has neighbours to check ({listed} listed)");
    assert_ne!(first, centres(&r), "the obstacles moved");
    assert!(relations.len() > 1, "the neighbour relation changed as the obstacles moved");
}
