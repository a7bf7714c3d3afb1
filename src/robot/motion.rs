//! From the oscillator to joint commands (pure): the paper's "commands
//! sending" step. At each loop, the pose of the dance at the phase 150 ms
//! ahead, to be reached in 150 ms, so the motion stays smooth while the loop
//! period stays under the horizon. Every angle is clamped to its joint's
//! limits (HeadPitch to the range the head shell allows at the commanded
//! HeadYaw), and each clamp is reported.

use std::f64::consts::TAU;

use crate::choreo::nao::{head_pitch_range, Joint, JOINT_COUNT};
use crate::choreo::{Choreography, Sampler};
use crate::protocol::ShowCue;

/// The paper's horizon: a command is the pose this far ahead, to be reached
/// in this long, seconds.
pub const HORIZON_S: f64 = 0.15;

/// One joint command: the animated joints, their angles, and the time to
/// reach them.
#[derive(Debug, Clone, PartialEq)]
pub struct JointCommand {
    /// Shared-clock time it was computed.
    pub time: f64,
    /// The joints (those the dance animates), in [`Joint`] order.
    pub joints: Vec<Joint>,
    /// Their angles, rad (hands 0..1), within limits.
    pub angles: Vec<f64>,
    /// Seconds to reach them.
    pub duration_s: f64,
}

impl JointCommand {
    /// The NAOqi names of the joints.
    pub fn names(&self) -> Vec<&'static str> {
        self.joints.iter().map(|j| j.name()).collect()
    }
}

/// An angle the dance asked for beyond what the joint allows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clamp {
    /// The joint.
    pub joint: Joint,
    /// What the dance asked for.
    pub asked: f64,
    /// What is commanded.
    pub sent: f64,
}

/// Holds the commands within each joint's motor speed: a target may move
/// from the one before by at most the joint's `max_speed` times the time
/// between them. Where the dance is faster than a motor (the validator
/// warns) the robot lags there and catches up, instead of being asked for
/// what its motors cannot do; after a jump in the music it turns to the
/// new place at full speed, not at once.
#[derive(Debug, Clone, Default)]
pub struct SpeedLimiter {
    last: Option<(f64, Vec<f64>)>,
}

impl SpeedLimiter {
    /// A limiter with no command before.
    pub fn new() -> Self {
        Self::default()
    }

    /// Limits `command` against the one before, in place; returns what it
    /// moved (asked: the dance's target, sent: the limited one).
    pub fn limit(&mut self, command: &mut JointCommand) -> Vec<Clamp> {
        let mut moved = Vec::new();
        if let Some((t0, prev)) = &self.last {
            let dt = (command.time - t0).max(0.0);
            if prev.len() == command.angles.len() {
                for ((a, p), j) in command.angles.iter_mut().zip(prev).zip(&command.joints) {
                    let step = j.spec().max_speed * dt;
                    let sent = a.clamp(p - step, p + step);
                    if sent != *a {
                        moved.push(Clamp {
                            joint: *j,
                            asked: *a,
                            sent,
                        });
                        *a = sent;
                    }
                }
            }
        }
        self.last = Some((command.time, command.angles.clone()));
        moved
    }
}

/// Counts oscillator cycles from the phase: +1 at each forward wrap
/// (φ jumps down by more than π), −1 at a backward one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleCounter {
    cycle: i64,
    last: Option<f64>,
}

impl CycleCounter {
    /// A counter that starts at `cycle`.
    pub fn new(cycle: i64) -> Self {
        Self { cycle, last: None }
    }

    /// Feeds the phase φ (any range); returns the cycle it falls in.
    pub fn update(&mut self, phase: f64) -> i64 {
        let phi = phase.rem_euclid(TAU);
        if let Some(last) = self.last {
            if phi - last < -std::f64::consts::PI {
                self.cycle += 1;
            } else if phi - last > std::f64::consts::PI {
                self.cycle -= 1;
            }
        }
        self.last = Some(phi);
        self.cycle
    }

    /// The current cycle.
    pub fn cycle(&self) -> i64 {
        self.cycle
    }

    /// Sets the cycle the current phase is in (agreed with the group).
    pub fn set(&mut self, cycle: i64) {
        self.cycle = cycle;
    }
}

/// Turns the oscillator into joint commands for one dance.
#[derive(Debug, Clone)]
pub struct Choreographer {
    sampler: Sampler,
    joints: Vec<Joint>,
    period_s: f64,
    horizon_s: f64,
}

impl Choreographer {
    /// For `dance`, with the paper's horizon.
    pub fn new(dance: &Choreography) -> Self {
        let sampler = Sampler::new(dance);
        let joints = sampler.animated();
        Self {
            sampler,
            joints,
            period_s: dance.period_s(),
            horizon_s: HORIZON_S,
        }
    }

    /// The command at shared time `time` for an oscillator at phase `phase`
    /// in cycle `cycle`: the pose at the phase `horizon` ahead (into the
    /// next cycle when it wraps), clamped, to be reached in `horizon`.
    pub fn command(&self, time: f64, phase: f64, cycle: i64) -> (JointCommand, Vec<Clamp>) {
        let omega = TAU / self.period_s;
        let ahead = phase.rem_euclid(TAU) + omega * self.horizon_s;
        let wraps = (ahead / TAU).floor();
        let k = cycle.saturating_add(wraps as i64).max(0) as u64;
        let pose = self.sampler.pose_at_phase(k, ahead - wraps * TAU);
        self.command_for(time, &pose)
    }

    /// The command at `time` under the operator's cue `show` (`None`: no
    /// show control, the dance runs as [`Self::command`]): armed or ended,
    /// the dance's first pose, held; started at server time T on the
    /// group's cycle K, the first pose until the pose ahead is T's, then the
    /// dance's cycle k − K, so that every robot starts its first cycle at T.
    pub fn command_in_show(
        &self,
        time: f64,
        phase: f64,
        cycle: i64,
        show: Option<ShowCue>,
    ) -> (JointCommand, Vec<Clamp>) {
        match show {
            None => self.command(time, phase, cycle),
            Some(ShowCue::Armed(_) | ShowCue::Ended(_)) => self.hold_first_pose(time),
            Some(ShowCue::Start {
                time: start,
                cycle: first,
            }) => {
                let ahead = phase.rem_euclid(TAU) + TAU / self.period_s * self.horizon_s;
                let wraps = (ahead / TAU).floor();
                let k = cycle.saturating_add(wraps as i64);
                if time + self.horizon_s < start || k < first {
                    self.hold_first_pose(time)
                } else {
                    self.command(time, phase, cycle.saturating_sub(first))
                }
            }
        }
    }

    /// The dance's first pose (its time 0), reached in `horizon`.
    pub fn hold_first_pose(&self, time: f64) -> (JointCommand, Vec<Clamp>) {
        let pose = self.sampler.pose_at_phase(0, 0.0);
        self.command_for(time, &pose)
    }

    /// The command that reaches `pose` (every angle clamped) in `horizon`.
    pub fn command_for(&self, time: f64, pose: &[f64; JOINT_COUNT]) -> (JointCommand, Vec<Clamp>) {
        let (angles, clamps) = clamp_pose(pose, &self.joints);
        (
            JointCommand {
                time,
                joints: self.joints.clone(),
                angles,
                duration_s: self.horizon_s,
            },
            clamps,
        )
    }
}

/// The angles of `joints` from `pose`, each within its joint's limits (a
/// value that is not finite goes to the middle of the range); HeadPitch
/// within the range allowed at the commanded HeadYaw.
pub fn clamp_pose(pose: &[f64; JOINT_COUNT], joints: &[Joint]) -> (Vec<f64>, Vec<Clamp>) {
    let mut clamps = Vec::new();
    let mut clamp = |j: Joint, v: f64, lo: f64, hi: f64| {
        let sent = if v.is_finite() {
            v.clamp(lo, hi)
        } else {
            0.5 * (lo + hi)
        };
        if sent != v {
            clamps.push(Clamp {
                joint: j,
                asked: v,
                sent,
            });
        }
        sent
    };
    let spec = |j: Joint| (j.spec().min, j.spec().max);
    let (ylo, yhi) = spec(Joint::HeadYaw);
    let yaw = clamp(Joint::HeadYaw, pose[Joint::HeadYaw.index()], ylo, yhi);
    let (plo, phi) = head_pitch_range(yaw);
    let angles = joints
        .iter()
        .map(|&j| match j {
            Joint::HeadYaw => yaw,
            Joint::HeadPitch => clamp(j, pose[j.index()], plo, phi),
            _ => {
                let (lo, hi) = spec(j);
                clamp(j, pose[j.index()], lo, hi)
            }
        })
        .collect();
    // A HeadYaw clamp is reported once even when HeadYaw is not sent.
    if !joints.contains(&Joint::HeadYaw) {
        clamps.retain(|c| c.joint != Joint::HeadYaw);
    }
    (angles, clamps)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_stay_within_the_motors_speed() {
        let joints = vec![Joint::HeadYaw, Joint::LHand];
        let command = |time: f64, yaw: f64| JointCommand {
            time,
            joints: joints.clone(),
            angles: vec![yaw, 0.5],
            duration_s: HORIZON_S,
        };
        let mut l = SpeedLimiter::new();
        let mut first = command(0.0, 0.0);
        assert!(l.limit(&mut first).is_empty(), "nothing before the first");
        // A jump of 1 rad in 10 ms: HeadYaw turns at most max_speed × 10 ms.
        let max = Joint::HeadYaw.spec().max_speed;
        let mut jump = command(0.01, 1.0);
        let moved = l.limit(&mut jump);
        assert_eq!(moved.len(), 1);
        assert!((jump.angles[0] - max * 0.01).abs() < 1e-12, "{}", jump.angles[0]);
        assert_eq!(jump.angles[1], 0.5, "the hand did not move");
        // It catches up, step by step, and then follows exactly.
        let mut t = 0.01;
        while jump.angles[0] < 1.0 {
            t += 0.01;
            jump = command(t, 1.0);
            l.limit(&mut jump);
        }
        let steps = (t / 0.01).round() as usize;
        assert_eq!(steps, (1.0 / (max * 0.01)).ceil() as usize);
        let mut slow = command(t + 0.01, 1.0 + 0.5 * max * 0.01);
        assert!(l.limit(&mut slow).is_empty(), "half the motor's speed passes");
    }

    #[test]
    fn the_cycle_counter_counts_wraps_both_ways() {
        let mut c = CycleCounter::new(3);
        assert_eq!(c.update(6.0), 3);
        assert_eq!(c.update(0.1), 4);
        assert_eq!(c.update(6.2), 3);
        assert_eq!(c.update(-0.1 + TAU), 3);
    }

    #[test]
    fn head_pitch_is_clamped_by_head_yaw_and_reported() {
        let mut pose = [0.0; JOINT_COUNT];
        pose[Joint::HeadYaw.index()] = 2.0;
        pose[Joint::HeadPitch.index()] = 0.5; // allowed at yaw 0, not at 2.0
        pose[Joint::LElbowRoll.index()] = 0.3; // above its −0.0349 limit
        let joints = [Joint::HeadYaw, Joint::HeadPitch, Joint::LElbowRoll];
        let (a, clamps) = clamp_pose(&pose, &joints);
        let (_, hi) = head_pitch_range(2.0);
        assert_eq!(a[0], 2.0);
        assert!((a[1] - hi).abs() < 1e-12 && hi < 0.5);
        assert_eq!(a[2], Joint::LElbowRoll.spec().max);
        assert_eq!(clamps.len(), 2);
        assert_eq!(clamps[0].joint, Joint::HeadPitch);
    }
}
