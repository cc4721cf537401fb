//! The neighbour ids of a decentralized observation message name the obstacles in its rows'
//! obstacle slots: slot k's offset is the position of obstacle `neighbours[k]` relative to the
//! observer, and empty slots say `u32::MAX`.

use envopt::service::registry::{Registry, WorldDefaults};
use envopt::service::request::Scope;
use envopt::service::Limits;
use envopt_protocol::{requests, Body, DType, Mode};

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
