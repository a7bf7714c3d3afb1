//! Posing a robot by dragging it in the 3D view (pure): the points one can
//! grab (head, elbows, hands, knees, feet), where they fall on the screen,
//! which is under the pointer, and how a drag turns the joints that move it.
//! A vertical drag turns the first joint of the pair (a pitch), a horizontal
//! one the second (a roll or a yaw); every value stays within its joint's
//! limits, HeadPitch within the range at the current HeadYaw.

use glam::{Mat4, Vec3, Vec4};

use crate::choreo::nao::{head_pitch_range, Joint};
use crate::choreo::{forward_kinematics, Pose};

/// A point of the figure that can be grabbed, and the joints it turns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grip {
    /// What it is, for the status line.
    pub name: &'static str,
    /// Turned by a vertical drag.
    pub vertical: Joint,
    /// Turned by a horizontal drag.
    pub horizontal: Joint,
    /// +1 or −1: a drag to the right turns `horizontal` this way.
    pub sign: f64,
    /// Where the point is, world coordinates (as `push_robot` places it).
    pub world: Vec3,
}

/// Radians per point of drag.
pub const RAD_PER_POINT: f64 = 0.01;

/// Where the grips of a robot in `pose` standing at `origin` are.
pub fn grips(pose: &Pose, origin: Vec3) -> Vec<Grip> {
    let f = forward_kinematics(pose);
    let lowest = f.feet[0][2].min(f.feet[1][2]) as f32;
    let base = origin + Vec3::new(0.0, 0.0, -lowest + 0.01);
    let w = |q: [f64; 3]| base + Vec3::new(q[0] as f32, q[1] as f32, q[2] as f32);
    use Joint::*;
    vec![
        Grip {
            name: "head",
            vertical: HeadPitch,
            horizontal: HeadYaw,
            sign: -1.0,
            world: w(f.head),
        },
        Grip {
            name: "left elbow",
            vertical: LShoulderPitch,
            horizontal: LShoulderRoll,
            sign: -1.0,
            world: w(f.elbows[0]),
        },
        Grip {
            name: "right elbow",
            vertical: RShoulderPitch,
            horizontal: RShoulderRoll,
            sign: -1.0,
            world: w(f.elbows[1]),
        },
        Grip {
            name: "left hand",
            vertical: LElbowYaw,
            horizontal: LElbowRoll,
            sign: 1.0,
            world: w(f.hands[0]),
        },
        Grip {
            name: "right hand",
            vertical: RElbowYaw,
            horizontal: RElbowRoll,
            sign: 1.0,
            world: w(f.hands[1]),
        },
        Grip {
            name: "left knee",
            vertical: LHipPitch,
            horizontal: LHipRoll,
            sign: -1.0,
            world: w(f.knees[0]),
        },
        Grip {
            name: "right knee",
            vertical: RHipPitch,
            horizontal: RHipRoll,
            sign: -1.0,
            world: w(f.knees[1]),
        },
        Grip {
            name: "left foot",
            vertical: LKneePitch,
            horizontal: LAnkleRoll,
            sign: -1.0,
            world: w(f.feet[0]),
        },
        Grip {
            name: "right foot",
            vertical: RKneePitch,
            horizontal: RAnkleRoll,
            sign: -1.0,
            world: w(f.feet[1]),
        },
    ]
}

/// A world point on a screen of `size` points (origin top left), or None
/// behind the camera.
pub fn project(view_proj: Mat4, p: Vec3, size: (f32, f32)) -> Option<(f32, f32)> {
    let c = view_proj * Vec4::new(p.x, p.y, p.z, 1.0);
    (c.w > 1e-6).then(|| {
        let (x, y) = (c.x / c.w, c.y / c.w);
        ((x + 1.0) * 0.5 * size.0, (1.0 - y) * 0.5 * size.1)
    })
}

/// The grip nearest to `at` on the screen, within `radius` points.
pub fn pick(grips: &[Grip], view_proj: Mat4, size: (f32, f32), at: (f32, f32), radius: f32) -> Option<Grip> {
    grips
        .iter()
        .filter_map(|g| {
            let (x, y) = project(view_proj, g.world, size)?;
            let d = (x - at.0).hypot(y - at.1);
            (d <= radius).then_some((d, *g))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, g)| g)
}

/// The pose after dragging `grip` by (dx, dy) points.
pub fn drag(pose: &Pose, grip: &Grip, dx: f32, dy: f32) -> Pose {
    let mut p = *pose;
    let turn = |p: &mut Pose, j: Joint, by: f64| {
        let v = p[j.index()];
        let v = if v.is_finite() { v } else { 0.0 };
        p[j.index()] = (v + by).clamp(j.spec().min, j.spec().max);
    };
    turn(&mut p, grip.vertical, f64::from(dy) * RAD_PER_POINT);
    turn(&mut p, grip.horizontal, f64::from(dx) * RAD_PER_POINT * grip.sign);
    let (lo, hi) = head_pitch_range(p[Joint::HeadYaw.index()]);
    let hp = &mut p[Joint::HeadPitch.index()];
    if hp.is_finite() {
        *hp = hp.clamp(lo, hi);
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::OrbitCamera;

    #[test]
    fn the_elbow_under_the_pointer_is_picked_and_a_drag_turns_the_shoulder() {
        let pose = [0.0; crate::choreo::JOINT_COUNT];
        let g = grips(&pose, Vec3::ZERO);
        let cam = OrbitCamera::framing(1);
        let size = (800.0, 600.0);
        let vp = cam.view_proj(size.0 / size.1);
        let elbow = g.iter().find(|g| g.name == "left elbow").expect("left elbow");
        let at = project(vp, elbow.world, size).expect("in front of the camera");
        let picked = pick(&g, vp, size, (at.0 + 3.0, at.1 - 2.0), 20.0).expect("picked");
        assert_eq!(picked.name, "left elbow");
        assert!(pick(&g, vp, size, (5.0, 5.0), 20.0).is_none(), "nothing in the corner");
        let p = drag(&pose, &picked, 0.0, 30.0);
        assert!((p[Joint::LShoulderPitch.index()] - 0.3).abs() < 1e-9);
        assert_eq!(p[Joint::LShoulderRoll.index()], 0.0);
        // Far past the limit: held at it.
        let p = drag(&pose, &picked, -10_000.0, 0.0);
        assert_eq!(p[Joint::LShoulderRoll.index()], Joint::LShoulderRoll.spec().max);
    }

    #[test]
    fn a_head_drag_keeps_head_pitch_in_the_range_of_its_yaw() {
        let pose = [0.0; crate::choreo::JOINT_COUNT];
        let head = grips(&pose, Vec3::ZERO)[0];
        let p = drag(&pose, &head, -200.0, 60.0);
        let (lo, hi) = head_pitch_range(p[Joint::HeadYaw.index()]);
        let pitch = p[Joint::HeadPitch.index()];
        assert!(
            pitch >= lo && pitch <= hi && (pitch - hi).abs() < 1e-9,
            "{pitch} in [{lo}, {hi}]"
        );
    }
}
