//! The 3D view's frame rate offscreen at 1280×720 with 8, 100 and 1 000
//! robots (issue 5's target: 100 robots at 30 frames per second or more on
//! this machine's software renderer). A frame is what the studio does each
//! frame: pose every robot from the dance (forward kinematics), build the
//! capsules, record and submit the render, and wait for the GPU.
//!
//! `cargo bench --bench render`; the adapter is printed first.

use std::hint::black_box;

use chorus::choreo::{demo, Sampler};
use chorus::render::{formation_capsules, Headless, OrbitCamera, RobotView, SceneRenderer, Target};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn frames(c: &mut Criterion) {
    let gpu = match Headless::new() {
        Ok(g) => g,
        Err(e) => {
            eprintln!("no GPU adapter, nothing to measure: {e}");
            return;
        }
    };
    eprintln!("adapter: {}", gpu.adapter);
    let dance = demo::demo_dance();
    let sampler = Sampler::new(&dance);
    let mut renderer = SceneRenderer::new(&gpu.device);
    let target = Target::new(&gpu.device, 1280, 720);
    let mut g = c.benchmark_group("render 1280x720");
    g.sample_size(10);
    g.throughput(Throughput::Elements(1));
    for robots in [8usize, 100, 1000] {
        let camera = OrbitCamera::framing(robots);
        let mut t = 0.0;
        g.bench_function(format!("{robots} robots"), |b| {
            b.iter(|| {
                t = (t + 1.0 / 30.0) % dance.duration_s;
                let views: Vec<RobotView> = (0..robots)
                    .map(|i| {
                        let mut pose = sampler.pose(t + i as f64 * 0.001);
                        for v in pose.iter_mut() {
                            if !v.is_finite() {
                                *v = 0.0;
                            }
                        }
                        RobotView {
                            pose,
                            place: i,
                            dim: false,
                            fall: 0.0,
                        }
                    })
                    .collect();
                let capsules = formation_capsules(&views, robots);
                let mut encoder = gpu.device.create_command_encoder(&Default::default());
                renderer.render(
                    &gpu.device,
                    &gpu.queue,
                    &mut encoder,
                    &target,
                    &camera.uniform(1280.0 / 720.0),
                    black_box(&capsules),
                );
                gpu.submit_and_wait(encoder)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, frames);
criterion_main!(benches);
