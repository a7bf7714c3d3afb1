//! What the 3D view shows, without the GPU: robots in a formation as
//! capsules posed by forward kinematics, and the orbit camera.

use glam::{Mat4, Vec3};

use crate::choreo::{forward_kinematics, Pose};

/// One capsule instance, as the vertex shader reads it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Capsule {
    /// One end (world, m).
    pub a: [f32; 3],
    /// Radius, m.
    pub radius: f32,
    /// The other end.
    pub b: [f32; 3],
    /// Padding to keep the colour aligned.
    pub _pad: f32,
    /// Linear RGB, alpha unused.
    pub color: [f32; 4],
}

/// The camera uniform.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CameraUniform {
    /// Projection × view.
    pub view_proj: [[f32; 4]; 4],
    /// Eye position (w unused).
    pub eye: [f32; 4],
    /// Direction towards the light (w unused).
    pub light: [f32; 4],
}

/// An orbit camera around a target: yaw and pitch in radians, distance in m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitCamera {
    /// The point looked at.
    pub target: Vec3,
    /// Around the vertical axis; 0 looks along −x (from in front of the robots).
    pub yaw: f32,
    /// Above the horizon.
    pub pitch: f32,
    /// From the target.
    pub distance: f32,
    /// Vertical field of view.
    pub fov_y: f32,
}

impl OrbitCamera {
    /// A camera that frames a formation of `robots`.
    pub fn framing(robots: usize) -> Self {
        let (w, d) = formation_extent(robots);
        let size = w.max(d).max(0.8);
        Self {
            // The middle of the formation (its rows run back from the front).
            target: Vec3::new(front_row_x(robots) - d / 2.0, 0.0, 0.25),
            yaw: 0.35,
            pitch: 0.32,
            distance: 0.9 + size * 1.25,
            fov_y: 40f32.to_radians(),
        }
    }

    /// Frames a formation of `places` in a view of `aspect` (width over
    /// height): the same direction, the target on the formation's middle,
    /// and the distance at which the sphere round every robot (head to
    /// feet, with a margin) fits the narrower field of view.
    pub fn frame_all(&mut self, places: usize, aspect: f32) {
        self.frame(&Formation::grid(places), aspect);
    }

    /// Frames every place of `formation`, as [`Self::frame_all`] does the
    /// grid.
    pub fn frame(&mut self, formation: &Formation, aspect: f32) {
        let (lo, hi) = formation.bounds();
        let (d, w) = (hi.x - lo.x, hi.y - lo.y);
        let centre = (lo + hi) / 2.0;
        let radius = ((d / 2.0 + 0.3).powi(2) + (w / 2.0 + 0.3).powi(2) + 0.32f32.powi(2)).sqrt();
        let fov_x = 2.0 * ((self.fov_y / 2.0).tan() * aspect.max(0.1)).atan();
        let fov = self.fov_y.min(fov_x);
        self.target = Vec3::new(centre.x, centre.y, 0.25);
        self.distance = (radius / (fov / 2.0).sin()).clamp(0.3, 60.0);
    }

    /// The eye position.
    pub fn eye(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        self.target + Vec3::new(cp * cy, cp * sy, sp) * self.distance
    }

    /// Projection × view for an aspect ratio (WebGPU depth 0..1).
    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        let proj = glam::camera::rh::proj::directx::perspective(self.fov_y, aspect.max(1e-3), 0.05, 100.0);
        let view = glam::camera::rh::view::look_at_mat4(self.eye(), self.target, Vec3::Z);
        proj * view
    }

    /// The uniform for the shaders.
    pub fn uniform(&self, aspect: f32) -> CameraUniform {
        let e = self.eye();
        CameraUniform {
            view_proj: self.view_proj(aspect).to_cols_array_2d(),
            eye: [e.x, e.y, e.z, 1.0],
            light: [0.4, 0.25, 1.0, 0.0],
        }
    }

    /// Orbit by a drag of (dx, dy) points.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.yaw -= dx * 0.01;
        self.pitch = (self.pitch + dy * 0.01).clamp(-0.1, 1.5);
    }

    /// Pan the target by a drag, in the view's plane.
    pub fn pan(&mut self, dx: f32, dy: f32) {
        let (sy, cy) = self.yaw.sin_cos();
        let right = Vec3::new(-sy, cy, 0.0);
        let k = self.distance * 0.002;
        self.target += right * (-dx * k) + Vec3::Z * (dy * k);
    }

    /// Zoom by a factor (> 1 moves closer).
    pub fn zoom(&mut self, factor: f32) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance / factor).clamp(0.3, 60.0);
        }
    }
}

/// Spacing between robots in the formation, m.
pub const SPACING: f32 = 0.6;
/// Robots per row.
pub const ROW: usize = 4;

fn formation_extent(robots: usize) -> (f32, f32) {
    let cols = formation_columns(robots);
    let rows = robots.div_ceil(cols.max(1));
    (
        (cols.saturating_sub(1)) as f32 * SPACING,
        (rows.saturating_sub(1)) as f32 * SPACING,
    )
}

/// Where robot `i` of `robots` stands (its torso's ground point), facing +x:
/// rows of four (or of √N past sixteen), centred across; one row stands on
/// the origin, and from two rows on the front row stands half a spacing
/// ahead of it with the others behind, so that rows added behind (robots
/// joining) never move those in front: up to sixteen places, a place's
/// position depends on its index alone once there are eight.
pub fn formation_position(i: usize, robots: usize) -> Vec3 {
    let cols = formation_columns(robots);
    let (w, _) = formation_extent(robots);
    let (row, col) = (i / cols, i % cols);
    Vec3::new(
        front_row_x(robots) - row as f32 * SPACING,
        col as f32 * SPACING - w / 2.0,
        0.0,
    )
}

/// Where each place of a formation stands: where the show set it on the
/// floor, else on the grid of [`formation_position`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Formation {
    /// The places (at least).
    pub places: usize,
    /// The show's floor positions, place by place from the first: x
    /// towards the audience, y to the robots' left, m.
    pub floor: Vec<[f32; 2]>,
}

impl Formation {
    /// `places` places on the grid.
    pub fn grid(places: usize) -> Self {
        Self {
            places,
            floor: Vec::new(),
        }
    }

    /// Where place `i` stands (its torso's ground point).
    pub fn position(&self, i: usize) -> Vec3 {
        match self.floor.get(i) {
            Some([x, y]) if x.is_finite() && y.is_finite() => Vec3::new(*x, *y, 0.0),
            _ => formation_position(i, self.places.max(i + 1)),
        }
    }

    /// The corners of the ground every place stands on.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        (0..self.places.max(1).max(self.floor.len()))
            .map(|i| self.position(i))
            .fold(
                (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
                |(lo, hi), p| (lo.min(p), hi.max(p)),
            )
    }
}

fn formation_columns(robots: usize) -> usize {
    robots.clamp(1, ROW.max(((robots as f32).sqrt()).ceil() as usize))
}

fn front_row_x(robots: usize) -> f32 {
    if robots > formation_columns(robots) {
        SPACING / 2.0
    } else {
        0.0
    }
}

/// The torso's height above the ground when standing straight (sole depth).
pub const TORSO_HEIGHT: f32 = 0.333;

/// Colours the palette keeps apart: 8 hues at each of 3 lightnesses.
pub const PALETTE_SIZE: usize = 24;

/// The colour of the robot in formation place `i`: one of
/// [`PALETTE_SIZE`] colours made to stay apart (OKLCH: eight hues 45°
/// apart at each of three lightnesses, each row's hues turned by 15° from
/// the last so that no two places share a hue), or grey when `dim`. Past
/// the palette the colours repeat.
pub fn robot_color(i: usize, dim: bool) -> [f32; 4] {
    if dim {
        return [0.35, 0.35, 0.37, 1.0];
    }
    let k = i % PALETTE_SIZE;
    let (row, hue) = (k / 8, k % 8);
    let lightness = [0.70, 0.55, 0.85][row];
    let chroma = [0.15, 0.14, 0.11][row];
    let h = (30.0 + 45.0 * hue as f64 + 15.0 * row as f64).to_radians();
    let [r, g, b] = oklab_to_srgb(lightness, chroma * h.cos(), chroma * h.sin());
    [r, g, b, 1.0]
}

/// OKLab (L, a, b) to gamma-encoded sRGB, each channel clamped to [0, 1]
/// (Björn Ottosson's matrices).
pub fn oklab_to_srgb(l: f64, a: f64, b: f64) -> [f32; 3] {
    let l_ = l + 0.396_337_777_4 * a + 0.215_803_757_3 * b;
    let m_ = l - 0.105_561_345_8 * a - 0.063_854_172_8 * b;
    let s_ = l - 0.089_484_177_5 * a - 1.291_485_548 * b;
    let (l3, m3, s3) = (l_.powi(3), m_.powi(3), s_.powi(3));
    let linear = [
        4.076_741_662_1 * l3 - 3.307_711_591_3 * m3 + 0.230_969_929_2 * s3,
        -1.268_438_004_6 * l3 + 2.609_757_401_1 * m3 - 0.341_319_396_5 * s3,
        -0.004_196_086_3 * l3 - 0.703_418_614_7 * m3 + 1.707_614_701 * s3,
    ];
    linear.map(|c| {
        let c = c.clamp(0.0, 1.0);
        let v = if c <= 0.003_130_8 {
            12.92 * c
        } else {
            1.055 * c.powf(1.0 / 2.4) - 0.055
        };
        v as f32
    })
}

/// Gamma-encoded sRGB to OKLab (L, a, b): to measure how far apart two
/// colours look.
pub fn srgb_to_oklab(rgb: [f32; 3]) -> [f64; 3] {
    let lin = rgb.map(|v| {
        let v = f64::from(v);
        if v <= 0.040_45 {
            v / 12.92
        } else {
            ((v + 0.055) / 1.055).powf(2.4)
        }
    });
    let l = 0.412_221_470_8 * lin[0] + 0.536_332_536_3 * lin[1] + 0.051_445_992_9 * lin[2];
    let m = 0.211_903_498_2 * lin[0] + 0.680_699_545_1 * lin[1] + 0.107_396_956_6 * lin[2];
    let s = 0.088_302_461_9 * lin[0] + 0.281_718_837_6 * lin[1] + 0.629_978_700_5 * lin[2];
    let (l, m, s) = (l.cbrt(), m.cbrt(), s.cbrt());
    [
        0.210_454_255_3 * l + 0.793_617_785 * m - 0.004_072_046_8 * s,
        1.977_998_495_1 * l - 2.428_592_205 * m + 0.450_593_709_9 * s,
        0.025_904_037_1 * l + 0.782_771_766_2 * m - 0.808_675_766 * s,
    ]
}

/// Appends the capsules of one NAO at `origin` (its ground point, facing
/// +x), posed by `pose` (joints not animated are 0).
pub fn push_robot(out: &mut Vec<Capsule>, pose: &Pose, origin: Vec3, color: [f32; 4]) {
    let f = forward_kinematics(pose);
    // Stand on the lower foot.
    let lowest = f.feet[0][2].min(f.feet[1][2]) as f32;
    let base = origin + Vec3::new(0.0, 0.0, -lowest + 0.01);
    let p = |q: [f64; 3]| -> [f32; 3] {
        let v = base + Vec3::new(q[0] as f32, q[1] as f32, q[2] as f32);
        [v.x, v.y, v.z]
    };
    let white = [0.92, 0.92, 0.94, 1.0];
    let mut cap = |a: [f64; 3], b: [f64; 3], radius: f32, color: [f32; 4]| {
        out.push(Capsule {
            a: p(a),
            radius,
            b: p(b),
            _pad: 0.0,
            color,
        })
    };
    let mid = |a: [f64; 3], b: [f64; 3]| [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0, (a[2] + b[2]) / 2.0];
    let hip_mid = mid(f.hips[0], f.hips[1]);
    let shoulder_mid = mid(f.shoulders[0], f.shoulders[1]);
    // Torso, shoulders, hips, head.
    cap(
        [hip_mid[0], hip_mid[1], hip_mid[2] + 0.03],
        [shoulder_mid[0], shoulder_mid[1], shoulder_mid[2] - 0.02],
        0.055,
        color,
    );
    cap(f.shoulders[0], f.shoulders[1], 0.03, white);
    cap(f.hips[0], f.hips[1], 0.03, white);
    cap(f.neck, f.head, 0.065, white);
    for s in 0..2 {
        cap(f.shoulders[s], f.elbows[s], 0.025, white);
        cap(f.elbows[s], f.wrists[s], 0.022, color);
        cap(f.wrists[s], f.hands[s], 0.02, white);
        cap(f.hips[s], f.knees[s], 0.032, white);
        cap(f.knees[s], f.ankles[s], 0.03, color);
        // The foot: from the heel to the toes, under the ankle.
        let foot = f.feet[s];
        let x = f.foot_axes[s][0];
        let heel = [
            foot[0] - x[0] * 0.04,
            foot[1] - x[1] * 0.04,
            foot[2] - x[2] * 0.04 + 0.012,
        ];
        let toe = [
            foot[0] + x[0] * 0.08,
            foot[1] + x[1] * 0.08,
            foot[2] + x[2] * 0.08 + 0.012,
        ];
        cap(heel, toe, 0.018, white);
    }
}

/// Capsules per robot.
pub const CAPSULES_PER_ROBOT: usize = 16;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formation_is_centred_and_evenly_spaced() {
        let ps: Vec<Vec3> = (0..8).map(|i| formation_position(i, 8)).collect();
        let c = ps.iter().fold(Vec3::ZERO, |a, p| a + *p) / 8.0;
        assert!(c.length() < 1e-5, "centred: {c}");
        assert!((ps[1].y - ps[0].y - SPACING).abs() < 1e-6);
        assert!(
            (ps[0].x - ps[4].x - SPACING).abs() < 1e-6,
            "second row behind the first"
        );
    }

    #[test]
    fn frame_all_keeps_every_robot_in_view_at_any_aspect() {
        for places in [1usize, 2, 8, 12, 16, 24, 100] {
            for aspect in [0.5f32, 1.0, 16.0 / 9.0, 3.0] {
                let mut cam = OrbitCamera::framing(8);
                cam.yaw = 0.9;
                cam.frame_all(places, aspect);
                let vp = cam.view_proj(aspect);
                for i in 0..places {
                    for z in [0.0, 0.58] {
                        let p = formation_position(i, places) + Vec3::new(0.0, 0.0, z);
                        let c = vp * p.extend(1.0);
                        let (x, y) = (c.x / c.w, c.y / c.w);
                        assert!(
                            c.w > 0.0 && x.abs() <= 1.0 && y.abs() <= 1.0,
                            "{places} places at aspect {aspect}: place {i} at ({x:.2}, {y:.2})"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn places_do_not_move_as_rows_are_added_behind() {
        for n in 9..=16 {
            for i in 0..8 {
                let (a, b) = (formation_position(i, 8), formation_position(i, n));
                assert!(
                    (a - b).length() < 1e-6,
                    "place {i} moved from {a} to {b} with {n} places"
                );
            }
        }
        // The camera still looks at the formation's middle.
        let c = (0..12).fold(Vec3::ZERO, |a, i| a + formation_position(i, 12)) / 12.0;
        assert!((OrbitCamera::framing(12).target.x - c.x).abs() < 1e-6);
    }

    #[test]
    fn the_palette_keeps_24_robots_apart_and_none_reads_as_stale_grey() {
        let lab: Vec<[f64; 3]> = (0..PALETTE_SIZE)
            .map(|i| {
                let c = robot_color(i, false);
                srgb_to_oklab([c[0], c[1], c[2]])
            })
            .collect();
        let d =
            |a: &[f64; 3], b: &[f64; 3]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        let mut closest = f64::MAX;
        for i in 0..lab.len() {
            for j in i + 1..lab.len() {
                closest = closest.min(d(&lab[i], &lab[j]));
            }
        }
        // A just-noticeable difference in OKLab is about 0.02.
        // 0.065 measured.
        assert!(closest > 0.06, "two robots' colours are {closest:.3} apart");
        let dim = robot_color(0, true);
        let grey = srgb_to_oklab([dim[0], dim[1], dim[2]]);
        for (i, c) in lab.iter().enumerate() {
            let chroma = c[1].hypot(c[2]);
            assert!(chroma > 0.07, "place {i} is nearly grey (chroma {chroma:.3})");
            assert!(d(c, &grey) > 0.1, "place {i} reads like the stale grey");
        }
        // The conversion round-trips.
        let back = oklab_to_srgb(lab[3][0], lab[3][1], lab[3][2]);
        let c = robot_color(3, false);
        assert!((back[0] - c[0]).abs() < 1e-3 && (back[2] - c[2]).abs() < 1e-3);
    }

    #[test]
    fn a_standing_robot_stands_on_the_floor_at_its_place() {
        let mut out = Vec::new();
        push_robot(
            &mut out,
            &[0.0; crate::choreo::JOINT_COUNT],
            Vec3::new(1.0, 2.0, 0.0),
            robot_color(0, false),
        );
        assert_eq!(out.len(), CAPSULES_PER_ROBOT);
        let lowest = out
            .iter()
            .map(|c| c.a[2].min(c.b[2]) - c.radius)
            .fold(f32::MAX, f32::min);
        assert!(lowest.abs() < 0.02, "on the floor: {lowest}");
        let head = out[3];
        assert!((head.b[2] - 0.55).abs() < 0.05, "head at NAO height: {}", head.b[2]);
        assert!((head.a[0] - 1.0).abs() < 0.01 && (head.a[1] - 2.0).abs() < 0.01);
    }

    #[test]
    fn the_camera_looks_at_its_target() {
        let cam = OrbitCamera::framing(8);
        let clip = cam.view_proj(16.0 / 9.0) * cam.target.extend(1.0);
        let ndc = clip.truncate() / clip.w;
        assert!(
            ndc.x.abs() < 1e-4 && ndc.y.abs() < 1e-4 && (0.0..1.0).contains(&ndc.z),
            "{ndc}"
        );
    }
}
