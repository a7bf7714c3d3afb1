//! The choreography loader on any text: parse, validate, and where it
//! validates without errors, sample poses over the dance and its phases.
#![no_main]

use chorus::choreo::{parse, validate, Sampler, Severity};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(dance) = parse(text, "fuzz.ron") else { return };
    let findings = validate(&dance);
    if findings.iter().any(|f| f.severity == Severity::Error) {
        return;
    }
    let sampler = Sampler::new(&dance);
    for i in 0..=8 {
        let t = dance.duration_s * f64::from(i) / 8.0;
        let _ = sampler.pose(t);
        let _ = sampler.pose_at_phase(u64::from(i as u8), t);
    }
});
