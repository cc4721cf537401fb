//! What one client cannot do to the daemon: the limits, bounded work, safe retries, pruned
//! names and strict bodies, checked on the registry itself (no network; the process-level cases
//! are in `daemon_process.rs`).

use envopt::service::registry::{Registry, WorldDefaults};
use envopt::service::request::Scope;
use envopt::service::Limits;
use envopt_protocol::{requests, Body, ErrorCode, Frame, WorldRef};

fn registry(limits: Limits) -> Registry {
    Registry::new("default", WorldDefaults::default(), limits)
}

fn ns(r: &mut Registry, f: Frame) -> Frame {
    r.handle(&Scope::Namespace, f).0.frame().expect("replies decode")
}

fn at(r: &mut Registry, world: &str, f: Frame) -> Frame {
    r.handle(&Scope::World(world.into()), f).0.frame().expect("replies decode")
}

fn error_of(f: &Frame) -> (ErrorCode, String) {
    match &f.header.body {
        Body::Error { code, message } => (*code, message.clone()),
        other => panic!("expected an error, got {other:?}"),
    }
}

fn created(f: &Frame) {
    assert!(matches!(f.header.body, Body::Created { .. }), "{f:?}");
}

#[test]
fn a_world_beyond_the_body_and_neighbour_limits_is_refused_before_it_is_built() {
    let mut r = registry(Limits::default());
    // The probe that asked for one 6.56 GB allocation.
    let huge = "[online]\nobstacles = 100000\nmax_observed_agents = 1024\nmax_observed_obstacles = 1024\n";
    let (code, message) = error_of(&ns(&mut r, requests::create("w", "online_continuous").with_config(huge).frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-observed = 64") && message.contains("1024"), "{message}");
    let many = "[online]\nagents = 100000\nobstacles = 100000\n";
    let (code, message) = error_of(&ns(&mut r, requests::create("w", "online_continuous").with_config(many).frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-bodies = 10000") && message.contains("200000"), "{message}");
    assert!(r.worlds.is_empty(), "nothing was created");
    // At the limits it works: 64 neighbours, and (with a limit of 14 bodies) the default world.
    let wide = "[online]\nmax_observed_agents = 64\nmax_observed_obstacles = 64\n";
    created(&ns(&mut r, requests::create("w", "online_continuous").with_config(wide).frame()));
    let mut tight = registry(Limits { bodies_per_world: 14, ..Limits::default() });
    created(&ns(&mut tight, requests::create("w", "online_continuous").frame()));
    let more = "[online]\nobstacles = 11\n";
    let (code, message) =
        error_of(&ns(&mut tight, requests::create("x", "online_continuous").with_config(more).frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-bodies = 14") && message.contains(": 15 "), "{message}");
}

#[test]
fn the_namespace_total_and_the_world_count_are_bounded() {
    let mut r = registry(Limits { bodies_per_namespace: 30, worlds_per_namespace: 3, ..Limits::default() });
    created(&ns(&mut r, requests::create("a", "online_continuous").frame())); // 14 bodies
    created(&ns(&mut r, requests::create("b", "online_continuous").frame())); // 28
    let (code, message) = error_of(&ns(&mut r, requests::create("c", "online_continuous").frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-namespace-bodies"), "{message}");
    // Closing gives the bodies back.
    at(&mut r, "a", requests::close("a"));
    created(&ns(&mut r, requests::create("c", "online_continuous").frame()));
    let small = "[online]\nagents = 1\nobstacles = 0\n";
    created(&ns(&mut r, requests::create("d", "online_continuous").with_config(small).frame()));
    let (code, message) = error_of(&ns(&mut r, requests::create("e", "online_continuous").with_config(small).frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-worlds = 3"), "{message}");
}

#[test]
fn an_offline_navigation_that_could_run_for_hours_is_refused_at_creation() {
    let mut r = registry(Limits::default());
    // The probe: no design rounds, a crawl, and 2^32 - 1 steps inside one step request.
    let crawl = "[offline]\nrounds = 0\nagent_max_speed = 0.0001\nagent_pref_speed = 0.0001\nmax_steps = 4294967295\n";
    let (code, message) = error_of(&ns(&mut r, requests::create("w", "offline_grid").with_config(crawl).frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-work"), "{message}");
    // The paper's setting is far inside the bound.
    created(&ns(&mut r, requests::create("w", "offline_grid").frame()));
}

#[test]
fn a_batch_beyond_the_work_limit_is_refused_before_any_world_steps() {
    // Two default online worlds: 14 bodies each, so one steps (14) and both together (28) not.
    let mut r = registry(Limits { work_per_request: 20, ..Limits::default() });
    let mut refs = Vec::new();
    for w in ["a", "b"] {
        created(&ns(&mut r, requests::create(w, "online_continuous").frame()));
        let reply = at(&mut r, w, requests::reset(w, 7));
        refs.push(WorldRef { world: w.into(), episode: reply.header.episode, step: 0 });
    }
    let (code, message) = error_of(&ns(&mut r, requests::step_batch(&refs, &[0.0; 40], 2)));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-work = 20") && message.contains("28"), "{message}");
    for w in ["a", "b"] {
        assert_eq!(r.worlds[w].step_index(), 0, "{w} did not step");
    }
    let one = at(&mut r, "a", requests::step("a", refs[0].episode, 0, &[0.0; 20], 2));
    assert!(matches!(one.header.body, Body::StepReply { .. }), "{one:?}");
}

#[test]
fn repeating_the_last_step_returns_the_same_reply() {
    let mut r = registry(Limits::default());
    created(&ns(&mut r, requests::create("w", "online_continuous").frame()));
    let episode = at(&mut r, "w", requests::reset("w", 3)).header.episode;
    let actions: Vec<f32> = (0..20).map(|k| 0.01 * k as f32 - 0.1).collect();
    let first = at(&mut r, "w", requests::step("w", episode, 0, &actions, 2));
    assert!(matches!(first.header.body, Body::StepReply { .. }), "{first:?}");
    let hash = r.worlds["w"].scenario.as_dyn().world().state_hash();
    // The reply was lost; the client sends the same request again.
    let again = at(&mut r, "w", requests::step("w", episode, 0, &actions, 2));
    assert_eq!(envopt_protocol::encode(&again), envopt_protocol::encode(&first), "the same bytes again");
    assert_eq!(r.worlds["w"].scenario.as_dyn().world().state_hash(), hash, "the world did not step twice");
    assert_eq!(r.worlds["w"].step_index(), 1);
    // The same step with other actions is not a retry.
    let other = at(&mut r, "w", requests::step("w", episode, 0, &[0.0; 20], 2));
    let (code, message) = error_of(&other);
    assert_eq!(code, ErrorCode::StaleMessage);
    assert!(message.contains("same actions"), "{message}");
    // The next step goes on as usual, and then step 0 is no longer the last one.
    let next = at(&mut r, "w", requests::step("w", episode, 1, &actions, 2));
    assert!(matches!(next.header.body, Body::StepReply { .. }), "{next:?}");
    assert_eq!(error_of(&at(&mut r, "w", requests::step("w", episode, 0, &actions, 2))).0, ErrorCode::StaleMessage);
    // A reset forgets the last step.
    let episode2 = at(&mut r, "w", requests::reset("w", 3)).header.episode;
    assert_eq!(error_of(&at(&mut r, "w", requests::step("w", episode, 1, &actions, 2))).0, ErrorCode::StaleMessage);
    assert!(episode2 > episode);
}

#[test]
fn closed_names_are_pruned_and_episode_ids_stay_monotonic() {
    let cap = 4;
    let mut r = registry(Limits { worlds_per_namespace: cap, ..Limits::default() });
    let mut last = std::collections::BTreeMap::new();
    for round in 0..3 {
        for k in 0..10 {
            let w = format!("w{k}");
            created(&ns(&mut r, requests::create(&w, "online_continuous").frame()));
            let mut episode = 0;
            for seed in 0..=round {
                episode = at(&mut r, &w, requests::reset(&w, seed)).header.episode;
            }
            if let Some(&before) = last.get(&w) {
                assert!(episode > before, "{w}: episode {episode} after {before}");
            }
            last.insert(w.clone(), episode);
            at(&mut r, &w, requests::close(&w));
            assert!(r.retired_names() <= cap, "{} names kept", r.retired_names());
        }
    }
    assert_eq!(r.retired_names(), cap);
}

#[test]
fn unknown_fields_are_refused_in_every_body() {
    let mut r = registry(Limits::default());
    created(&ns(&mut r, requests::create("w", "online_continuous").frame()));
    for body in [
        r#"{"kind":"close","world":1}"#,
        r#"{"kind":"spec","extra":true}"#,
        r#"{"kind":"state","x":0}"#,
        r#"{"kind":"list","all":true}"#,
        r#"{"kind":"reset","seed":1,"hard":true}"#,
    ] {
        let v = envopt_protocol::PROTOCOL_VERSION;
        let header = format!(r#"{{"v":{v},"world":"w","episode":0,"step":0,"body":{body},"arrays":[]}}"#);
        let mut bytes = b"EO".to_vec();
        bytes.extend_from_slice(&v.to_le_bytes());
        bytes.extend_from_slice(&(header.len() as u32).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        let err = envopt_protocol::decode(&bytes).expect_err(body);
        assert!(err.to_string().contains("unknown field"), "{body}: {err}");
    }
    assert!(r.worlds.contains_key("w"), "nothing was closed");
}

#[test]
fn owners_and_realtime_worlds_have_quotas_of_their_own() {
    let limits =
        Limits { worlds_per_owner: 2, bodies_per_owner: 20, realtime_worlds: 2, tick_rate: 30.0, ..Limits::default() };
    let mut r = registry(limits);
    let small = "[online]\nagents = 1\nobstacles = 0\n";
    let mine = |w: &str| requests::create(w, "online_continuous").with_owner("alice");
    created(&ns(&mut r, mine("a").frame())); // 14 bodies
    let (code, message) = error_of(&ns(&mut r, mine("b").frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-owner-bodies = 20") && message.contains("owner \"alice\""), "{message}");
    created(&ns(&mut r, mine("b").with_config(small).frame()));
    let (code, message) = error_of(&ns(&mut r, mine("c").with_config(small).frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-owner-worlds = 2"), "{message}");
    // Another owner, and worlds without one, are not held to alice's quota.
    created(&ns(&mut r, requests::create("c", "online_continuous").with_owner("bob").frame()));
    created(&ns(&mut r, requests::create("d", "online_continuous").frame()));
    let (code, message) =
        error_of(&ns(&mut r, requests::create("e", "online_continuous").with_owner("no/slash").frame()));
    assert_eq!(code, ErrorCode::InvalidRequest, "{message}");

    // Realtime: 20 Hz + 10 Hz fit in 30 ticks/s, a third 20 Hz world does not; nor a third world.
    let rt = |w: &str, ms: u64| {
        requests::create(w, "online_continuous").with_mode(envopt_protocol::Mode::Realtime).with_period_ms(ms)
    };
    created(&ns(&mut r, rt("r1", 50).frame()));
    let (code, message) = error_of(&ns(&mut r, rt("r2", 20).frame()));
    assert_eq!(code, ErrorCode::LimitExceeded);
    assert!(message.contains("--max-tick-rate = 30") && message.contains("70.0"), "{message}");
    created(&ns(&mut r, rt("r2", 100).frame()));
    let (code, message) = error_of(&ns(&mut r, rt("r3", 1000).frame()));
    assert!(code == ErrorCode::LimitExceeded && message.contains("--max-realtime-worlds = 2"), "{message}");
    // Lockstep worlds are not realtime ones.
    let ls = requests::create("l", "online_continuous").with_mode(envopt_protocol::Mode::Lockstep);
    created(&ns(&mut r, ls.frame()));
}

#[test]
fn a_world_is_closed_a_grace_period_after_its_owner_is_gone_unless_the_owner_comes_back() {
    use std::collections::BTreeSet;
    use std::time::{Duration, Instant};
    let mut r = registry(Limits::default());
    r.lease_grace = Duration::from_secs(10);
    let t0 = Instant::now();
    let present = |names: &[&str]| names.iter().map(|s| s.to_string()).collect::<BTreeSet<String>>();
    r.update_leases(present(&["alice", "bob"]), t0);
    for (w, o) in [("a1", Some("alice")), ("a2", Some("alice")), ("b", Some("bob")), ("free", None)] {
        let mut c = requests::create(w, "online_continuous");
        if let Some(o) = o {
            c = c.with_owner(o);
        }
        created(&ns(&mut r, c.frame()));
    }
    assert_eq!(r.next_due(), None, "every owner is there: nothing is due");
    // Both owners' tokens go; bob's comes back 5 s later.
    r.update_leases(present(&[]), t0 + Duration::from_secs(1));
    assert_eq!(r.next_due(), Some(t0 + Duration::from_secs(11)));
    r.update_leases(present(&["bob"]), t0 + Duration::from_secs(6));
    r.on_timer(t0 + Duration::from_secs(10));
    assert_eq!(r.worlds.len(), 4, "not before the grace period is over");
    r.on_timer(t0 + Duration::from_secs(11));
    let left: Vec<&String> = r.worlds.keys().collect();
    assert_eq!(left, ["b", "free"], "alice's worlds are closed, bob's and the unowned one stay");
    assert_eq!(r.expired, 2);
    // A request on one of them says why it is gone, at its key and in a batch.
    let (code, message) = error_of(&at(&mut r, "a1", requests::reset("a1", 0)));
    assert_eq!(code, ErrorCode::LeaseExpired, "{message}");
    assert!(
        message.contains("\"alice\"") && message.contains("10000 ms") && message.contains("--lease-grace-ms"),
        "{message}"
    );
    let batch = requests::step_batch(&[WorldRef { world: "a2".into(), episode: 1, step: 0 }], &[0.0; 20], 2);
    assert_eq!(error_of(&ns(&mut r, batch)).0, ErrorCode::LeaseExpired);
    // A name never used is just not found; a re-created name forgets its expiry.
    assert_eq!(error_of(&at(&mut r, "never", requests::reset("never", 0))).0, ErrorCode::WorldNotFound);
    created(&ns(&mut r, requests::create("a1", "online_continuous").frame()));
    assert!(matches!(at(&mut r, "a1", requests::close("a1")).header.body, Body::Closed {}));
    assert_eq!(error_of(&at(&mut r, "a1", requests::reset("a1", 0))).0, ErrorCode::WorldNotFound);
    // A later absence of bob starts a new grace period from then.
    r.update_leases(present(&[]), t0 + Duration::from_secs(20));
    assert_eq!(r.next_due(), Some(t0 + Duration::from_secs(30)));
    // A world created for an owner the daemon has not seen yet gets the grace period too.
    created(&ns(&mut r, requests::create("c", "online_continuous").with_owner("carol").frame()));
    assert!(r.worlds["c"].lease_expires.is_some());
    r.update_leases(present(&["carol"]), t0 + Duration::from_secs(21));
    assert!(r.worlds["c"].lease_expires.is_none());
    // Its bodies are given back: the same name can be created again after expiry.
    r.on_timer(t0 + Duration::from_secs(30));
    assert_eq!(r.worlds.keys().collect::<Vec<_>>(), ["c", "free"]);
}
