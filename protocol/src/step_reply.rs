//! The step reply: every listed world's outcome as arrays, in the order of the request, so that
//! a client decodes a batch of any size without a per-world loop (`numpy.frombuffer` on each).
//!
//! | array | dtype | shape | content |
//! |---|---|---|---|
//! | `observations` | f32 | [Σ rows, width] | each world's observation rows |
//! | `rewards` | f32 | [Σ obstacles] | one per obstacle |
//! | `episode` | u64 | [W] | episode id |
//! | `step` | u64 | [W] | step index after the step |
//! | `done` | u8 | [W, 2] | terminated, truncated (0 or 1) |
//! | `state_hash` | u64 | [W] | FNV-1a hash of the exact world state after the step |
//! | `overlaps` | u32 | [W, 2] | agent–agent, agent–obstacle overlaps |
//! | `counts` | u32 | [W, 3] | observation rows, obstacles, agents of each world |
//! | `blocked` | u8 | [Σ obstacles] | 1 where the obstacle's move was stopped by contact |
//! | `arrived` | u8 | [Σ agents] | 1 where the agent arrived in this step |
//!
//! The body lists the episodes that ended in this step (`finished`: world index and summary);
//! the header carries the world, episode and step when one world was stepped, and `""`, 0, 0
//! for a batch.

use crate::codec::{ArrayLayout, Frame, FrameWriter};
use crate::error::DecodeError;
use crate::message::{Body, DType, FinishedEpisode, Header, StepInfo, WorldOutcome};
use crate::PROTOCOL_VERSION;

/// The arrays of a step reply, in frame order.
pub const ARRAYS: [&str; 10] =
    ["observations", "rewards", "episode", "step", "done", "state_hash", "overlaps", "counts", "blocked", "arrived"];

/// One world's share of a step reply.
#[derive(Clone, Copy, Debug)]
pub struct WorldPart<'a> {
    pub outcome: &'a WorldOutcome,
    /// `rows × width` values.
    pub observations: &'a [f32],
    pub rows: u32,
    /// One per obstacle.
    pub rewards: &'a [f32],
    pub agents: u32,
}

/// Encodes a step reply, each world's values written straight into the frame's buffer.
/// `world`, `episode`, `step` go in the header (see the module).
pub fn encode(world: &str, episode: u64, step: u64, width: u32, parts: &[WorldPart]) -> Vec<u8> {
    let n = parts.len() as u32;
    let rows: u32 = parts.iter().map(|p| p.rows).sum();
    let obstacles: u32 = parts.iter().map(|p| p.rewards.len() as u32).sum();
    let agents: u32 = parts.iter().map(|p| p.agents).sum();
    let finished = parts
        .iter()
        .enumerate()
        .filter_map(|(k, p)| p.outcome.info.episode.clone().map(|summary| FinishedEpisode { index: k as u32, summary }))
        .collect();
    let header = Header { v: PROTOCOL_VERSION, world: world.into(), episode, step, body: Body::StepReply { finished } };
    let layouts = [
        ArrayLayout::new("observations", DType::F32, &[rows, width]),
        ArrayLayout::new("rewards", DType::F32, &[obstacles]),
        ArrayLayout::new("episode", DType::U64, &[n]),
        ArrayLayout::new("step", DType::U64, &[n]),
        ArrayLayout::new("done", DType::U8, &[n, 2]),
        ArrayLayout::new("state_hash", DType::U64, &[n]),
        ArrayLayout::new("overlaps", DType::U32, &[n, 2]),
        ArrayLayout::new("counts", DType::U32, &[n, 3]),
        ArrayLayout::new("blocked", DType::U8, &[obstacles]),
        ArrayLayout::new("arrived", DType::U8, &[agents]),
    ];
    let mut w = FrameWriter::new(&header, &layouts);
    for p in parts {
        w.f32s(p.observations);
    }
    w.end_array();
    for p in parts {
        w.f32s(p.rewards);
    }
    w.end_array();
    for p in parts {
        w.u64(p.outcome.episode);
    }
    w.end_array();
    for p in parts {
        w.u64(p.outcome.step);
    }
    w.end_array();
    for p in parts {
        w.u8(p.outcome.terminated as u8).u8(p.outcome.truncated as u8);
    }
    w.end_array();
    for p in parts {
        w.u64(p.outcome.info.state_hash);
    }
    w.end_array();
    for p in parts {
        w.u32(p.outcome.info.agent_agent_overlaps).u32(p.outcome.info.agent_obstacle_overlaps);
    }
    w.end_array();
    for p in parts {
        w.u32(p.rows).u32(p.rewards.len() as u32).u32(p.agents);
    }
    w.end_array();
    let mut mask = Vec::new();
    for p in parts {
        w.bytes(indices_to_mask(&p.outcome.info.blocked, p.rewards.len(), &mut mask));
    }
    w.end_array();
    for p in parts {
        w.bytes(indices_to_mask(&p.outcome.info.arrived, p.agents as usize, &mut mask));
    }
    w.finish()
}

fn indices_to_mask<'a>(indices: &[u32], n: usize, mask: &'a mut Vec<u8>) -> &'a [u8] {
    mask.clear();
    mask.resize(n, 0);
    for &i in indices {
        if let Some(m) = mask.get_mut(i as usize) {
            *m = 1;
        }
    }
    mask
}

/// The outcomes of a step reply, one per world in the order of the request.
pub fn outcomes(frame: &Frame) -> Result<Vec<WorldOutcome>, DecodeError> {
    let Body::StepReply { finished } = &frame.header.body else {
        return Err(DecodeError::Header(format!("expected a step_reply, got {}", frame.header.body.kind())));
    };
    let counts = values(frame, "counts", DType::U32, 3)?;
    let n = counts.len() / 3;
    let episode = values(frame, "episode", DType::U64, 1)?;
    let step = values(frame, "step", DType::U64, 1)?;
    let done = values(frame, "done", DType::U8, 2)?;
    let state_hash = values(frame, "state_hash", DType::U64, 1)?;
    let overlaps = values(frame, "overlaps", DType::U32, 2)?;
    let blocked = values(frame, "blocked", DType::U8, 1)?;
    let arrived = values(frame, "arrived", DType::U8, 1)?;
    let (obstacles, agents): (u64, u64) =
        (0..n).fold((0, 0), |(o, a), k| (o + counts[3 * k + 1], a + counts[3 * k + 2]));
    for (name, len, want) in [
        ("episode", episode.len(), n as u64),
        ("step", step.len(), n as u64),
        ("done", done.len() / 2, n as u64),
        ("state_hash", state_hash.len(), n as u64),
        ("overlaps", overlaps.len() / 2, n as u64),
        ("blocked", blocked.len(), obstacles),
        ("arrived", arrived.len(), agents),
    ] {
        if len as u64 != want {
            return Err(DecodeError::Array {
                name: name.into(),
                reason: format!("holds {len} entries, the counts array says {want}"),
            });
        }
    }
    let mut out = Vec::with_capacity(n);
    let (mut o, mut a) = (0usize, 0usize);
    for k in 0..n {
        let (m, g) = (counts[3 * k + 1] as usize, counts[3 * k + 2] as usize);
        let mask = |v: &[u64]| v.iter().enumerate().filter(|(_, &b)| b != 0).map(|(j, _)| j as u32).collect();
        out.push(WorldOutcome {
            episode: episode[k],
            step: step[k],
            terminated: done[2 * k] != 0,
            truncated: done[2 * k + 1] != 0,
            info: StepInfo {
                blocked: mask(&blocked[o..o + m]),
                agent_agent_overlaps: overlaps[2 * k] as u32,
                agent_obstacle_overlaps: overlaps[2 * k + 1] as u32,
                arrived: mask(&arrived[a..a + g]),
                episode: None,
                state_hash: state_hash[k],
            },
        });
        o += m;
        a += g;
    }
    for f in finished {
        let slot = out.get_mut(f.index as usize).ok_or_else(|| {
            DecodeError::Header(format!("finished episode of world {} in a reply of {n} worlds", f.index))
        })?;
        slot.info.episode = Some(f.summary.clone());
    }
    Ok(out)
}

/// An array's values widened to u64, checked for its dtype and a last dimension of `width`.
fn values(frame: &Frame, name: &str, dtype: DType, width: u32) -> Result<Vec<u64>, DecodeError> {
    let a = frame.array(name)?;
    let bad = |reason: String| DecodeError::Array { name: name.into(), reason };
    if a.dtype != dtype {
        return Err(bad(format!("expected {dtype:?}, got {:?}", a.dtype)));
    }
    let expected_rank = if width == 1 { 1 } else { 2 };
    if a.shape.len() != expected_rank || (width != 1 && a.shape[1] != width) {
        return Err(bad(format!(
            "shape {:?}, expected [n{}]",
            a.shape,
            if width == 1 { String::new() } else { format!(", {width}") }
        )));
    }
    Ok(match dtype {
        DType::U8 => a.data.iter().map(|&b| b as u64).collect(),
        DType::U32 | DType::F32 => {
            a.data.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as u64).collect()
        }
        DType::U64 => a.data.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes"))).collect(),
    })
}
