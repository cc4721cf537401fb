//! Codec round trips, the golden files in `testdata/`, and decoders that never panic.

use envopt_protocol::*;
use proptest::prelude::*;

/// Two worlds' outcomes: the second blocked obstacle 1, saw agent 2 arrive and ended its episode.
fn outcomes() -> Vec<WorldOutcome> {
    vec![
        WorldOutcome {
            episode: 3,
            step: 18,
            terminated: false,
            truncated: false,
            info: StepInfo { agent_agent_overlaps: 1, state_hash: 0x0123_4567_89ab_cdef, ..Default::default() },
        },
        WorldOutcome {
            episode: 1,
            step: 500,
            terminated: false,
            truncated: true,
            info: StepInfo {
                blocked: vec![1],
                agent_obstacle_overlaps: 2,
                arrived: vec![2],
                episode: Some(EpisodeSummary { seed: 9, success_rate: 0.75, steps: 500, ..Default::default() }),
                state_hash: u64::MAX,
                ..Default::default()
            },
        },
    ]
}

fn step_reply() -> Frame {
    let o = outcomes();
    let observations = [0.0, 1.5, -2.25, 3.0, 1e-3, f32::MAX, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0];
    let parts = [
        step_reply::WorldPart {
            outcome: &o[0],
            observations: &observations[..6],
            rows: 2,
            rewards: &[0.5, -1.0],
            agents: 3,
        },
        step_reply::WorldPart {
            outcome: &o[1],
            observations: &observations[6..],
            rows: 2,
            rewards: &[0.25, 2.0],
            agents: 3,
        },
    ];
    decode(&step_reply::encode("", 0, 0, 3, &parts)).unwrap()
}

#[test]
fn step_reply_outcomes_round_trip() {
    let f = step_reply();
    assert_eq!(step_reply::outcomes(&f).unwrap(), outcomes());
    let names: Vec<&str> = f.arrays.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, step_reply::ARRAYS);
    assert_eq!(f.array("observations").unwrap().shape, [4, 3]);
    assert_eq!(f.array("blocked").unwrap().data, [0, 0, 0, 1]);
    assert_eq!(f.array("arrived").unwrap().data, [0, 0, 0, 0, 0, 1]);
    assert_eq!(f.array("done").unwrap().data, [0, 0, 0, 1]);
    // A reply whose arrays disagree with its counts is a typed error.
    let mut bad = f.clone();
    bad.arrays.iter_mut().find(|a| a.name == "arrived").unwrap().data.pop();
    bad.arrays.iter_mut().find(|a| a.name == "arrived").unwrap().shape = vec![5];
    assert!(matches!(step_reply::outcomes(&bad), Err(DecodeError::Array { .. })));
}

#[test]
fn round_trip() {
    let f = step_reply();
    let bytes = encode(&f);
    assert_eq!(&bytes[..2], b"EO");
    assert_eq!(decode(&bytes).unwrap(), f);
    // Arrays start at multiples of 8.
    let h = u32::from_le_bytes(bytes[4..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + h]).unwrap();
    for a in header["arrays"].as_array().unwrap() {
        assert_eq!(a["offset"].as_u64().unwrap() % 8, 0);
    }
}

#[test]
fn version_mismatch_names_both_versions() {
    let mut bytes = encode(&Frame::new("", 0, 0, Body::Hello { client: "t".into(), capabilities: vec![] }));
    bytes[2..4].copy_from_slice(&7u16.to_le_bytes());
    let e = decode(&bytes).unwrap_err();
    assert_eq!(e, DecodeError::VersionMismatch { peer: 7, ours: PROTOCOL_VERSION });
    let text = e.to_string();
    assert!(text.contains('7') && text.contains(&PROTOCOL_VERSION.to_string()), "{text}");
}

#[test]
fn malformed_frames_are_typed_errors() {
    let good = encode(&step_reply());
    assert!(matches!(decode(&good[..5]), Err(DecodeError::TooShort(5))));
    assert!(matches!(decode(b"XX\x01\x00\x00\x00\x00\x00"), Err(DecodeError::BadMagic(_))));
    // Truncated: the arrays' bytes are missing.
    assert!(matches!(decode(&good[..good.len() - 4]), Err(DecodeError::Array { .. })));
    // Header length beyond the frame.
    let mut long = good.clone();
    long[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(decode(&long), Err(DecodeError::HeaderOutOfBounds { .. })));
    // Wrong types in the header.
    let json = br#"{"v":2,"world":5,"episode":0,"step":0,"body":{"kind":"close"}}"#;
    let mut bad = b"EO\x02\x00".to_vec();
    bad.extend_from_slice(&(json.len() as u32).to_le_bytes());
    bad.extend_from_slice(json);
    assert!(matches!(decode(&bad), Err(DecodeError::Header(_))));
    // Unknown message kind.
    let json = br#"{"v":2,"world":"w","episode":0,"step":0,"body":{"kind":"launch_missiles"}}"#;
    let mut bad = b"EO\x02\x00".to_vec();
    bad.extend_from_slice(&(json.len() as u32).to_le_bytes());
    bad.extend_from_slice(json);
    assert!(matches!(decode(&bad), Err(DecodeError::Header(_))));
    // Oversized.
    assert!(matches!(decode(&vec![0u8; MAX_FRAME_BYTES + 1]), Err(DecodeError::TooLarge(_))));
}

fn testdata(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata").join(name)
}

/// The golden messages the Python client decodes in its own tests. `ENVOPT_BLESS=1`
/// rewrites them (only when the format changes on purpose, with a version bump).
fn golden() -> Vec<(&'static str, Frame)> {
    let spec = Spec {
        scenario: "online_continuous".into(),
        mode: Mode::Centralized,
        agents: 4,
        obstacles: 2,
        observation: SpaceSpec { rows: 2, width: 3, dtype: DType::F32, low: None, high: None, discrete: None },
        action: SpaceSpec { rows: 2, width: 2, dtype: DType::F32, low: Some(-0.1), high: Some(0.1), discrete: None },
        max_steps: 500,
        time_step: 1.0,
        communication_radius: 2.0,
        max_observed_agents: 4,
        max_observed_obstacles: 8,
        bounds: [0.0, 0.0, 10.0, 10.0],
        grid: None,
        scale: 1,
        tile: None,
    };
    // `online.scale = 3`: three 10 × 10 tiles along x.
    let scaled = Spec {
        agents: 12,
        obstacles: 6,
        observation: SpaceSpec { rows: 6, ..spec.observation.clone() },
        action: SpaceSpec { rows: 6, ..spec.action.clone() },
        bounds: [0.0, 0.0, 30.0, 10.0],
        scale: 3,
        tile: Some([10.0, 10.0]),
        ..spec.clone()
    };
    let offline = Spec {
        scenario: "offline_grid".into(),
        agents: 2,
        obstacles: 3,
        observation: SpaceSpec {
            rows: 1,
            width: 4 * 8 * 6,
            dtype: DType::F32,
            low: Some(0.0),
            high: Some(1.0),
            discrete: None,
        },
        action: SpaceSpec { rows: 1, width: 1, dtype: DType::F32, low: Some(0.0), high: Some(4.0), discrete: Some(5) },
        communication_radius: 0.0,
        max_observed_agents: 0,
        max_observed_obstacles: 0,
        bounds: [0.0, 0.0, 6.0, 8.0],
        grid: Some(GridSpec {
            width: 6,
            height: 8,
            planes: 4,
            cell_size: 1.0,
            rounds: 2,
            turns: 6,
            turn_order: vec![0, 1, 2],
            corridor_plane: false,
        }),
        ..spec.clone()
    };
    vec![
        (
            "hello.bin",
            Frame::new("", 0, 0, Body::Hello { client: "golden".into(), capabilities: vec!["batch".into()] }),
        ),
        (
            "step.bin",
            Frame::new("w0", 3, 17, Body::Step { worlds: vec![WorldRef { world: "w0".into(), episode: 3, step: 17 }] })
                .with(Array::f32("actions", &[2, 2], &[0.05, -0.05, 0.0, 0.1])),
        ),
        ("step_reply.bin", step_reply()),
        ("spec_reply.bin", Frame::new("w0", 0, 0, Body::SpecReply { spec })),
        ("spec_reply_offline.bin", Frame::new("g0", 0, 0, Body::SpecReply { spec: offline })),
        ("spec_reply_scaled.bin", Frame::new("w1", 0, 0, Body::SpecReply { spec: scaled })),
        (
            "error.bin",
            Frame::new(
                "w9",
                0,
                0,
                Body::Error {
                    code: ErrorCode::WorldNotFound,
                    message: "no world \"w9\" in namespace \"default\"".into(),
                },
            ),
        ),
        (
            "observation.bin",
            Frame::new("w0", 1, 5, Body::Observation { obstacle: 1 })
                .with(Array::f32("observation", &[3], &[1.0, 2.0, 3.0]))
                .with(Array::u32("neighbours", &[3], &[4, 0, u32::MAX]))
                .with(Array::u32("listeners", &[2], &[0, 4])),
        ),
        (
            "message.bin",
            Frame::new("w0", 1, 6, Body::Message { obstacle: 2, layer: 1 })
                .with(Array::f32("hidden", &[4], &[0.5, -0.25, 1.0, 0.0]))
                .with(Array::f32("position", &[2], &[3.5, 4.25])),
        ),
        (
            "episode.bin",
            Frame::new(
                "w0",
                1,
                120,
                Body::Episode {
                    summary: EpisodeSummary {
                        seed: 7,
                        success_rate: 1.0,
                        spl: 0.875,
                        pct_speed: 0.75,
                        steps: 120,
                        defaulted: vec![0, 3],
                        ..Default::default()
                    },
                    timing: None,
                },
            ),
        ),
        (
            "episode_timing.bin",
            Frame::new(
                "w0",
                2,
                200,
                Body::Episode {
                    summary: EpisodeSummary { seed: 8, steps: 200, ..Default::default() },
                    timing: Some(EpisodeTiming {
                        steps: 200,
                        reset_us: 812.5,
                        simulation_us: 40960.25,
                        observations_us: 10240.5,
                        publications_us: 20480.75,
                        publications: 2000,
                    }),
                },
            ),
        ),
    ]
}

#[test]
fn golden_files_decode_to_the_expected_messages() {
    for (name, frame) in golden() {
        let path = testdata(name);
        if std::env::var_os("ENVOPT_BLESS").is_some() {
            std::fs::write(&path, encode(&frame)).unwrap();
        }
        let bytes =
            std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e} (run with ENVOPT_BLESS=1 once)", path.display()));
        assert_eq!(decode(&bytes).unwrap(), frame, "{name}");
        assert_eq!(encode(&frame), bytes, "{name}: encoding changed");
    }
}

/// A frame with the given header JSON and `data` bytes after it.
fn raw(header: &str, data: usize) -> Vec<u8> {
    let mut b = b"EO\x02\x00".to_vec();
    b.extend_from_slice(&(header.len() as u32).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.resize(b.len() + data, 0);
    b
}

#[test]
fn arrays_cannot_alias_or_amplify() {
    // Two arrays on the same bytes (an amplification attempt): refused.
    let h = r#"{"v":2,"world":"","episode":0,"step":0,"body":{"kind":"list"},"arrays":[{"name":"a","dtype":"u8","shape":[64],"offset":128,"nbytes":64},{"name":"b","dtype":"u8","shape":[64],"offset":128,"nbytes":64}]}"#;
    assert!(matches!(decode(&raw(h, 400)), Err(DecodeError::Array { .. })));
    // Misaligned, duplicate names, too many arrays: refused.
    let h = r#"{"v":2,"world":"","episode":0,"step":0,"body":{"kind":"list"},"arrays":[{"name":"a","dtype":"u8","shape":[4],"offset":250,"nbytes":4}]}"#;
    assert!(matches!(decode(&raw(h, 400)), Err(DecodeError::Array { .. })));
    let many: Vec<String> =
        (0..65).map(|i| format!(r#"{{"name":"a{i}","dtype":"u8","shape":[0],"offset":4096,"nbytes":0}}"#)).collect();
    let h =
        format!(r#"{{"v":2,"world":"","episode":0,"step":0,"body":{{"kind":"list"}},"arrays":[{}]}}"#, many.join(","));
    assert!(matches!(decode(&raw(&h, 5000)), Err(DecodeError::Array { .. })));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn decode_never_panics_on_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = decode(&bytes);
    }

    /// A valid prefix and a well-formed header whose arrays claim arbitrary offsets, sizes and
    /// shapes: a typed error or a frame, never a panic, and never more array bytes than the
    /// frame holds.
    #[test]
    fn decode_never_panics_on_hostile_array_tables(
        arrays in prop::collection::vec((0u64..600, 0u64..600, prop::collection::vec(0u32..40, 0..3), 0u8..4), 0..6),
        data in 0usize..512,
    ) {
        let metas: Vec<String> = arrays.iter().enumerate().map(|(i, (offset, nbytes, shape, t))| {
            let dtype = ["f32", "u8", "u32", "u64"][*t as usize];
            format!(r#"{{"name":"a{i}","dtype":"{dtype}","shape":{shape:?},"offset":{offset},"nbytes":{nbytes}}}"#)
        }).collect();
        let h = format!(r#"{{"v":2,"world":"w","episode":1,"step":2,"body":{{"kind":"list"}},"arrays":[{}]}}"#, metas.join(","));
        let bytes = raw(&h, data);
        if let Ok(f) = decode(&bytes) {
            let total: usize = f.arrays.iter().map(|a| a.data.len()).sum();
            prop_assert!(total <= bytes.len());
        }
    }

    #[test]
    fn decode_never_panics_on_mutated_frames(flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8), cut in any::<prop::sample::Index>()) {
        let mut bytes = encode(&step_reply());
        for (i, v) in flips {
            let k = i.index(bytes.len());
            bytes[k] = v;
        }
        let n = cut.index(bytes.len() + 1);
        let _ = decode(&bytes[..n]);
        let _ = decode(&bytes);
    }
}
