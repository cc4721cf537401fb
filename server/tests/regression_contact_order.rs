//! Regression (review finding): contact resolution used to read flags set earlier in the same
//! sweep, so which of two obstacles driving into each other got stopped depended on their
//! indices. Now both are stopped, whatever the order.

use envopt::sim::{Obstacle, Rect, Vec2, World, WorldConfig};

fn world(order: [usize; 2]) -> World {
    // A at x∈[0,1] moving +x, B at x∈[1.15,2.15] moving −x: after one step the targets
    // overlap by 0.05 m.
    let a = Obstacle::new(Rect::from_corners(Vec2::new(0.0, 4.0), Vec2::new(1.0, 5.0)), 0.1, 0.1);
    let b = Obstacle::new(Rect::from_corners(Vec2::new(1.15, 4.0), Vec2::new(2.15, 5.0)), 0.1, 0.1);
    let bodies = [a, b];
    let config = WorldConfig { bounds: Rect::from_corners(Vec2::zeros(), Vec2::new(10.0, 10.0)), ..Default::default() };
    World::new(config, vec![], order.iter().map(|&k| bodies[k].clone()).collect()).unwrap()
}

#[test]
fn head_on_obstacles_are_both_stopped_in_either_order() {
    let mut ab = world([0, 1]);
    let mut ba = world([1, 0]);
    let r1 = ab.step(&[Vec2::new(0.1, 0.0), Vec2::new(-0.1, 0.0)]).unwrap();
    let r2 = ba.step(&[Vec2::new(-0.1, 0.0), Vec2::new(0.1, 0.0)]).unwrap();
    assert_eq!(r1.blocked, vec![true, true]);
    assert_eq!(r2.blocked, vec![true, true]);
    assert_eq!(ab.obstacles[0].rect, ba.obstacles[1].rect);
    assert_eq!(ab.obstacles[1].rect, ba.obstacles[0].rect);
}

#[test]
fn a_follower_is_stopped_with_its_leader() {
    // B drives into A's old place while A drives into the wall: A is stopped by the bounds,
    // then B by A.
    let a = Obstacle::new(Rect::from_corners(Vec2::new(8.95, 4.0), Vec2::new(9.95, 5.0)), 0.1, 0.1);
    let b = Obstacle::new(Rect::from_corners(Vec2::new(7.9, 4.0), Vec2::new(8.9, 5.0)), 0.1, 0.1);
    for order in [[0usize, 1], [1, 0]] {
        let bodies = [a.clone(), b.clone()];
        let config =
            WorldConfig { bounds: Rect::from_corners(Vec2::zeros(), Vec2::new(10.0, 10.0)), ..Default::default() };
        let mut w = World::new(config, vec![], order.iter().map(|&k| bodies[k].clone()).collect()).unwrap();
        let r = w.step(&[Vec2::new(0.1, 0.0), Vec2::new(0.1, 0.0)]).unwrap();
        assert_eq!(r.blocked, vec![true, true], "order {order:?}");
    }
}
