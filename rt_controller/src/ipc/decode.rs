//! Checking sidecar commands before they reach the cycle: unknown codes, non-rigid poses,
//! targets outside the workspace and broken replays are refused here, with a reason.
//! Replays arrive in chunks and are assembled and planned here (this allocates; the link
//! thread is not real-time).

use nalgebra::Isometry3;
use osil_shared::config::{ControllerConfig, WorkspaceBox};
use osil_shared::demo::DemoSample;
use osil_shared::ipc::{Command, CommandKind, Reason, MAX_REPLAY_WAYPOINTS, REPLAY_CHUNK_LEN};
use osil_shared::limits::{CartesianLimits, PANDA_LIMITS};
use osil_shared::se3::isometry_from_franka;

use crate::control::{Action, RtCommand};
use crate::motion::replay::ReplayPlan;

/// A refused command: why, in a code and in words.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// The command's number.
    pub seq: u64,
    /// Its subtask.
    pub subtask: u32,
    /// The reason code.
    pub reason: Reason,
    /// The reason in words.
    pub detail: String,
}

/// Turns command payloads into checked [`RtCommand`]s.
pub struct CommandDecoder {
    /// The configured limits.
    configured: CartesianLimits,
    /// The limits replays are planned within: the configured ones times the speed scale.
    limits: CartesianLimits,
    workspace: WorkspaceBox,
    max_gripper_width_m: f64,
    replay: Option<PartialReplay>,
}

struct PartialReplay {
    seq: u64,
    chunks_seen: u32,
    chunk_count: u32,
    samples: Vec<DemoSample>,
}

impl CommandDecoder {
    /// A decoder for the configured limits, workspace and gripper.
    pub fn new(config: &ControllerConfig) -> Self {
        Self {
            configured: config.limits,
            limits: config.limits,
            workspace: config.workspace,
            max_gripper_width_m: config.arm.sim.gripper_max_width_m,
            replay: None,
        }
    }

    /// Checks one payload. `commanded` is the arm's latest commanded pose (a replay's
    /// workspace check starts there). `Ok(None)`: a replay chunk that is not the last.
    ///
    /// Long because it is the command decoder's dispatch: one arm per command kind of the link,
    /// each checking its own payload and naming the reason it refuses.
    pub fn decode(
        &mut self,
        command: &Command,
        commanded: &Isometry3<f64>,
    ) -> Result<Option<RtCommand>, Refusal> {
        let refuse = |reason: Reason, detail: String| Refusal {
            seq: command.seq,
            subtask: command.subtask,
            reason,
            detail,
        };
        let Some(kind) = CommandKind::from_code(command.kind) else {
            return Err(refuse(
                Reason::BadCommand,
                format!("unknown command kind {}", command.kind),
            ));
        };
        let action = match kind {
            CommandKind::Hold => Action::Hold,
            CommandKind::Stop => Action::Stop,
            CommandKind::SpeedScale => {
                let scale = command.speed_scale;
                let limits = self.configured.scaled(scale);
                if !(scale.is_finite() && scale > 0.0 && scale <= 1.0) {
                    return Err(refuse(
                        Reason::BadCommand,
                        format!("speed scale {scale} outside (0, 1]"),
                    ));
                }
                if let Err(e) = limits.check_within(&PANDA_LIMITS) {
                    return Err(refuse(
                        Reason::BadCommand,
                        format!("speed scale {scale}: limits.{e}"),
                    ));
                }
                self.limits = limits;
                Action::SpeedScale(scale)
            }
            CommandKind::Align => Action::Align,
            CommandKind::GoTo => {
                let pose = isometry_from_franka(&command.pose)
                    .map_err(|e| refuse(Reason::NotRigid, format!("goto pose: {e}")))?;
                let p = pose.translation.vector;
                if !self.workspace.contains(&[p.x, p.y, p.z]) {
                    return Err(refuse(
                        Reason::OutsideWorkspace,
                        format!("goto target [{:.3}, {:.3}, {:.3}] m", p.x, p.y, p.z),
                    ));
                }
                Action::GoTo(pose)
            }
            CommandKind::Gripper => {
                let w = command.gripper_width_m;
                if !(w.is_finite() && (0.0..=self.max_gripper_width_m).contains(&w)) {
                    return Err(refuse(
                        Reason::BadCommand,
                        format!(
                            "gripper width {w} m outside 0–{} m",
                            self.max_gripper_width_m
                        ),
                    ));
                }
                Action::Gripper {
                    width_m: w,
                    grasp: command.gripper_grasp != 0,
                }
            }
            CommandKind::ReplayChunk => match self.add_chunk(command) {
                Err(detail) => {
                    self.replay = None;
                    return Err(refuse(Reason::BadReplay, detail));
                }
                Ok(None) => return Ok(None),
                Ok(Some(samples)) => {
                    let plan = ReplayPlan::from_samples(&samples, &self.limits)
                        .and_then(|plan| {
                            plan.check_workspace(commanded, &self.workspace)?;
                            Ok(plan)
                        })
                        .map_err(|e| refuse(Reason::BadReplay, e.to_string()))?;
                    Action::Replay(plan)
                }
            },
        };
        Ok(Some(RtCommand {
            seq: command.seq,
            subtask: command.subtask,
            action,
        }))
    }

    /// Adds a chunk; returns the whole replay's samples when this was its last chunk.
    fn add_chunk(&mut self, c: &Command) -> Result<Option<Vec<DemoSample>>, String> {
        check_chunk_sizes(c)?;
        if c.chunk_index == 0 {
            self.replay = Some(PartialReplay {
                seq: c.seq,
                chunks_seen: 0,
                chunk_count: c.chunk_count,
                samples: Vec::with_capacity(c.chunk_count as usize * REPLAY_CHUNK_LEN),
            });
        }
        let Some(partial) = self.replay.as_mut() else {
            return Err(format!(
                "chunk {} of replay {} arrived without its first chunk",
                c.chunk_index, c.seq
            ));
        };
        if partial.seq != c.seq
            || partial.chunk_count != c.chunk_count
            || partial.chunks_seen != c.chunk_index
        {
            return Err(format!(
                "chunk {} of replay {} does not follow chunk {} of replay {} (a chunk was lost?)",
                c.chunk_index,
                c.seq,
                partial.chunks_seen.saturating_sub(1),
                partial.seq
            ));
        }
        for (i, w) in c.waypoints[..c.waypoint_count as usize].iter().enumerate() {
            let (t_s, pose, gripper_width_m) = waypoint(c.chunk_index, i, w)?;
            partial.samples.push(DemoSample {
                index: partial.samples.len() as u64,
                t_s,
                pose,
                gripper_width_m,
            });
        }
        partial.chunks_seen += 1;
        if partial.chunks_seen < partial.chunk_count {
            return Ok(None);
        }
        Ok(self.replay.take().map(|p| p.samples))
    }
}

/// A chunk's count and its waypoint count within what the link carries.
fn check_chunk_sizes(c: &Command) -> Result<(), String> {
    let max_chunks = (MAX_REPLAY_WAYPOINTS / REPLAY_CHUNK_LEN) as u32;
    if c.chunk_count == 0 || c.chunk_count > max_chunks {
        return Err(format!(
            "chunk_count {} outside 1–{max_chunks}",
            c.chunk_count
        ));
    }
    if c.waypoint_count as usize > REPLAY_CHUNK_LEN {
        return Err(format!(
            "waypoint_count {} above {REPLAY_CHUNK_LEN}",
            c.waypoint_count
        ));
    }
    Ok(())
}

/// Waypoint `i` of chunk `chunk`, checked: its time, rigid pose and width.
fn waypoint(
    chunk: u32,
    i: usize,
    w: &osil_shared::ipc::Waypoint,
) -> Result<(f64, Isometry3<f64>, f64), String> {
    let pose =
        isometry_from_franka(&w.o_t_ee).map_err(|e| format!("chunk {chunk} waypoint {i}: {e}"))?;
    if !(w.t_s.is_finite() && w.gripper_width_m.is_finite()) {
        return Err(format!(
            "chunk {chunk} waypoint {i}: non-finite time or width"
        ));
    }
    Ok((w.t_s, pose, w.gripper_width_m))
}

#[cfg(test)]
mod tests {
    use super::*;
    use osil_shared::config::parse_toml;
    use osil_shared::ipc::Waypoint;
    use osil_shared::se3::isometry_to_franka;
    use std::path::Path;

    fn decoder() -> CommandDecoder {
        let text = include_str!("../../../config/mock.toml");
        let config: ControllerConfig = parse_toml(Path::new("config/mock.toml"), text).unwrap();
        CommandDecoder::new(&config)
    }

    fn start() -> Isometry3<f64> {
        Isometry3::translation(0.4, 0.0, 0.4)
    }

    /// A replay of `n` waypoints, 10 ms apart, 0.1 mm per step along x, in chunks.
    fn replay_chunks(seq: u64, n: usize) -> Vec<Command> {
        let count = n.div_ceil(REPLAY_CHUNK_LEN);
        (0..count)
            .map(|k| {
                let mut c = Command::new(seq, 1, CommandKind::ReplayChunk);
                c.chunk_index = k as u32;
                c.chunk_count = count as u32;
                let first = k * REPLAY_CHUNK_LEN;
                let last = n.min(first + REPLAY_CHUNK_LEN);
                c.waypoint_count = (last - first) as u32;
                for (slot, i) in (first..last).enumerate() {
                    c.waypoints[slot] = Waypoint {
                        t_s: i as f64 * 0.01,
                        o_t_ee: isometry_to_franka(&Isometry3::translation(
                            i as f64 * 1e-4,
                            0.0,
                            0.0,
                        )),
                        gripper_width_m: 0.08,
                    };
                }
                c
            })
            .collect()
    }

    #[test]
    fn a_chunked_replay_is_assembled_in_order() {
        let mut d = decoder();
        let chunks = replay_chunks(7, 150);
        assert_eq!(chunks.len(), 3);
        assert!(d.decode(&chunks[0], &start()).unwrap().is_none());
        assert!(d.decode(&chunks[1], &start()).unwrap().is_none());
        let cmd = d.decode(&chunks[2], &start()).unwrap().unwrap();
        let Action::Replay(plan) = cmd.action else {
            panic!("not a replay")
        };
        assert_eq!(plan.len(), 150);
        assert!((plan.relative_end().translation.x - 149e-4).abs() < 1e-12);
    }

    #[test]
    fn a_speed_scale_is_checked_and_slows_the_replays_planned_after_it() {
        // A replay at 0.5 m/s: faster than the limits allow, so its timing follows them.
        let fast = |seq| {
            let mut chunks = replay_chunks(seq, 50);
            for w in &mut chunks[0].waypoints[..50] {
                w.o_t_ee[12] *= 50.0;
            }
            chunks
        };
        let duration = |d: &mut CommandDecoder, seq| {
            let Action::Replay(plan) = d.decode(&fast(seq)[0], &start()).unwrap().unwrap().action
            else {
                panic!("not a replay")
            };
            plan.duration_s()
        };
        let mut d = decoder();
        let full = duration(&mut d, 1);
        let mut scale = Command::new(2, 0, CommandKind::SpeedScale);
        for bad in [0.0, -0.5, 1.01, f64::NAN, f64::INFINITY, 1e-4] {
            scale.speed_scale = bad;
            let e = d.decode(&scale, &start()).unwrap_err();
            assert_eq!(e.reason, Reason::BadCommand, "{bad}");
            assert!(e.detail.contains("speed scale"), "{}", e.detail);
        }
        assert!(
            (duration(&mut d, 3) - full).abs() < 1e-9,
            "refused scales change nothing"
        );
        scale.speed_scale = 0.3;
        let cmd = d.decode(&scale, &start()).unwrap().unwrap();
        assert!(matches!(cmd.action, Action::SpeedScale(s) if s == 0.3));
        let slow = duration(&mut d, 4);
        assert!(slow > 2.5 * full, "{slow} s at 0.3 against {full} s");
    }

    #[test]
    fn a_lost_chunk_refuses_the_replay() {
        let mut d = decoder();
        let chunks = replay_chunks(7, 150);
        d.decode(&chunks[0], &start()).unwrap();
        let e = d.decode(&chunks[2], &start()).unwrap_err();
        assert_eq!(e.reason, Reason::BadReplay);
        assert!(e.detail.contains("lost"), "{}", e.detail);
        // The next complete replay still goes through.
        let fresh = replay_chunks(8, 10);
        assert!(d.decode(&fresh[0], &start()).unwrap().is_some());
    }

    #[test]
    fn bad_commands_are_refused_with_reasons() {
        let mut d = decoder();
        let mut c = Command::new(1, 0, CommandKind::GoTo);
        c.pose = isometry_to_franka(&Isometry3::translation(2.0, 0.0, 0.3));
        assert_eq!(
            d.decode(&c, &start()).unwrap_err().reason,
            Reason::OutsideWorkspace
        );
        c.pose[0] = 1.2;
        assert_eq!(d.decode(&c, &start()).unwrap_err().reason, Reason::NotRigid);
        c.kind = 99;
        assert_eq!(
            d.decode(&c, &start()).unwrap_err().reason,
            Reason::BadCommand
        );
        let mut g = Command::new(2, 0, CommandKind::Gripper);
        g.gripper_width_m = f64::NAN;
        assert_eq!(
            d.decode(&g, &start()).unwrap_err().reason,
            Reason::BadCommand
        );
        let far = replay_chunks(3, 10);
        let outside = Isometry3::translation(0.84, 0.0, 0.4);
        let mut long = far[0];
        long.waypoints[9].o_t_ee = isometry_to_franka(&Isometry3::translation(0.05, 0.0, 0.0));
        assert_eq!(
            d.decode(&long, &outside).unwrap_err().reason,
            Reason::BadReplay
        );
    }
}
