//! The authoring views' frame on the 149 s Vangelis dance (1 721 keys):
//! the dope sheet and the curve view built and tessellated by egui, as the
//! studio does every frame while one edits (the GPU upload apart).
//!
//! `cargo bench --bench timeline`. Needs the Choregraphe fixtures
//! (`$CHORUS_FIXTURES`, else `../shared/fixtures/choregraphe`).

use std::path::PathBuf;

use chorus::choreo::edit::Document;
use chorus::choreo::{choregraphe, Joint, Sampler};
use chorus::music::wave::Outline;
use chorus::studio::timeline::{curve_view, dope_sheet, Backdrop, TimelineState};
use criterion::{criterion_group, criterion_main, Criterion};

fn vangelis() -> Document {
    let dir = std::env::var_os("CHORUS_FIXTURES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/choregraphe"));
    let imported = choregraphe::import_file(&dir.join("vangelis_dance.behavior.xar"), None)
        .unwrap_or_else(|e| panic!("the Vangelis fixture ({e}): set CHORUS_FIXTURES"));
    Document::new(imported.choreography, None)
}

fn frame(c: &mut Criterion) {
    let mut doc = vangelis();
    let keys: usize = doc.dance().tracks.iter().map(|t| t.keys.len()).sum();
    println!("Vangelis: {keys} keys, {:.1} s", doc.dance().duration_s);
    // The right arm's keys selected: three curves with their handles.
    let tracks: Vec<usize> = ["RShoulderPitch", "RShoulderRoll", "RElbowRoll"]
        .iter()
        .filter_map(|n| Joint::from_name(n).and_then(|j| doc.track_of(j)))
        .collect();
    doc.select(doc.keys_in(&tracks, 0.0, 200.0));
    let sampler = Sampler::new(doc.dance());
    // A beat every 0.5 s, bars of four, and a 149 s outline of noise under
    // the keys: the whole backdrop the studio draws.
    let beats: Vec<f64> = (0..600).map(|i| i as f64 * 0.5).collect();
    let downbeats: Vec<f64> = beats.iter().copied().step_by(4).collect();
    let marks = chorus::music::tempo::marks(&beats, &downbeats);
    let rate = 22_050;
    let noise: Vec<f32> = (0..rate * 150)
        .map(|i| ((i * 7_919 % 1_000) as f32 / 1_000.0 - 0.5) * 0.6)
        .collect();
    let outline = Outline::new(&noise, rate as u32, 1);
    let backdrop = Backdrop {
        marks: &marks,
        period_s: 4.0,
        music: Some((&outline, 0.0)),
    };
    let ctx = egui::Context::default();
    let input = || egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(1600.0, 900.0))),
        ..Default::default()
    };
    let mut group = c.benchmark_group("timeline frame (dope sheet + curve view, 1600x900)");
    for (label, zoom) in [("the whole 149 s", 9.5_f32), ("20 s", 70.0)] {
        let mut state = TimelineState::default();
        state.zoom = zoom;
        let mut playhead = 12.0;
        group.bench_function(label, |b| {
            b.iter(|| {
                let out = ctx.run_ui(input(), |ui| {
                    dope_sheet(ui, &mut doc, &mut state, &mut playhead, &backdrop);
                    curve_view(ui, &mut doc, &mut state, &sampler, playhead, 300.0);
                });
                ctx.tessellate(out.shapes, out.pixels_per_point)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, frame);
criterion_main!(benches);
