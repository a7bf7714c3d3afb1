//! The 3D view of the swarm: what it shows ([`scene`], pure) and how the
//! GPU draws it ([`gpu`]: our own wgpu pipelines, offscreen, with depth).
//! The studio shows the same target through an egui-wgpu paint callback;
//! `chorus render` reads it back to a PNG.

pub mod gpu;
pub mod pose_drag;
pub mod scene;

pub use gpu::{adapters, GpuError, Headless, SceneRenderer, Target};
pub use scene::{formation_position, push_robot, robot_color, Capsule, OrbitCamera};

use crate::choreo::Pose;

/// One robot to draw: its pose and whether it is greyed out (stale).
#[derive(Debug, Clone, Copy)]
pub struct RobotView {
    /// Joint angles (NaN: not animated, drawn at 0).
    pub pose: Pose,
    /// Grey (stale, or not heard from).
    pub dim: bool,
}

/// The capsules of a formation, robot `i` at formation place `i`.
pub fn formation_capsules(robots: &[RobotView]) -> Vec<Capsule> {
    let mut out = Vec::with_capacity(robots.len() * scene::CAPSULES_PER_ROBOT);
    for (i, r) in robots.iter().enumerate() {
        push_robot(
            &mut out,
            &r.pose,
            formation_position(i, robots.len()),
            robot_color(i, r.dim),
        );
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
    let capsules = formation_capsules(robots);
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
