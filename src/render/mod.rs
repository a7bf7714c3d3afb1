//! The 3D view of the swarm: what it shows ([`scene`], pure) and how the
//! GPU draws it ([`gpu`]: our own wgpu pipelines, offscreen, with depth).
//! The studio shows the same target through an egui-wgpu paint callback;
//! `chorus render` reads it back to a PNG.

pub mod gpu;
pub mod pose_drag;
pub mod scene;

pub use gpu::{adapters, GpuError, Headless, SceneRenderer, Target};
pub use scene::{formation_position, push_robot, robot_color, Capsule, Formation, OrbitCamera};

use crate::choreo::Pose;

/// One robot to draw: its pose, its place in the formation (which sets
/// where it stands and its colour) and whether it is greyed out (stale).
#[derive(Debug, Clone, Copy)]
pub struct RobotView {
    /// Joint angles (NaN: not animated, drawn at 0).
    pub pose: Pose,
    /// Its formation place.
    pub place: usize,
    /// Grey (stale, or not heard from).
    pub dim: bool,
    /// How far it has fallen onto its back: 0 standing, 1 lying.
    pub fall: f32,
}

/// The capsules of a formation of `places` places (at least as many as
/// the robots' places need) on the grid, each robot at its place, in its
/// colour.
pub fn formation_capsules(robots: &[RobotView], places: usize) -> Vec<Capsule> {
    formation_capsules_on(robots, &Formation::grid(places))
}

/// The capsules of the robots standing where `formation` puts their places.
pub fn formation_capsules_on(robots: &[RobotView], formation: &Formation) -> Vec<Capsule> {
    let places = robots.iter().map(|r| r.place + 1).fold(formation.places, usize::max);
    let formation = Formation {
        places,
        floor: formation.floor.clone(),
    };
    let mut out = Vec::with_capacity(robots.len() * scene::CAPSULES_PER_ROBOT);
    for r in robots {
        let origin = formation.position(r.place);
        let from = out.len();
        push_robot(&mut out, &r.pose, origin, robot_color(r.place, r.dim));
        if r.fall > 0.0 {
            // Onto its back: turned about the line through its feet (across
            // it), lifted by a limb's thickness as it comes to lie.
            let angle = r.fall.clamp(0.0, 1.0) * std::f32::consts::FRAC_PI_2;
            let turn = glam::Quat::from_rotation_y(-angle);
            let lift = glam::Vec3::new(0.0, 0.0, 0.06 * r.fall.clamp(0.0, 1.0));
            let moved = |p: [f32; 3]| {
                let v = origin + turn * (glam::Vec3::from(p) - origin) + lift;
                [v.x, v.y, v.z]
            };
            for c in &mut out[from..] {
                c.a = moved(c.a);
                c.b = moved(c.b);
            }
        }
    }
    out
}

/// Renders a formation offscreen and returns RGBA8 pixels, row by row.
pub fn render_rgba(
    gpu: &Headless,
    renderer: &mut SceneRenderer,
    target: &Target,
    camera: &OrbitCamera,
    robots: &[RobotView],
) -> Result<Vec<u8>, GpuError> {
    let capsules = formation_capsules(robots, robots.len());
    let (w, h) = target.size;
    let mut encoder = gpu.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("chorus render"),
    });
    renderer.render(
        &gpu.device,
        &gpu.queue,
        &mut encoder,
        target,
        &camera.uniform(w as f32 / h as f32),
        &capsules,
    );
    gpu.read(target, encoder)
}
