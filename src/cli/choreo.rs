//! `chorus check`, `sample`, `import`, `export`: choreography files.

use std::path::PathBuf;

use anyhow::{bail, Context as _};
use clap::Args;

use chorus::choreo::{self, choregraphe, Sampler, Severity};

#[derive(Args, Debug)]
pub struct CheckArgs {
    /// A choreography (.ron).
    file: PathBuf,
}

#[derive(Args, Debug)]
pub struct SampleArgs {
    /// A choreography (.ron).
    file: PathBuf,
    /// Times in seconds, comma-separated.
    #[arg(long, value_delimiter = ',', conflicts_with = "phase")]
    at: Vec<f64>,
    /// CYCLE:PHI — the pose at phase PHI (rad) of oscillator cycle CYCLE.
    #[arg(long)]
    phase: Option<String>,
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// A Choregraphe behavior.xar, .crg or Python export (.py).
    file: PathBuf,
    /// Where to write the choreography (.ron).
    #[arg(short, long, required_unless_present = "list")]
    output: Option<PathBuf>,
    /// The timeline to import: its box name, its path (`root/Pos: Blow
    /// Kisses`) or `#N`, its index in `--list` (default: the one with the
    /// most keys of its own).
    #[arg(long)]
    timeline: Option<String>,
    /// List the file's timelines (a XAR or .crg) with their fps, duration
    /// and curves, and import nothing.
    #[arg(long)]
    list: bool,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// A choreography (.ron).
    file: PathBuf,
    /// Write Choregraphe's Python bezier form here.
    #[arg(long)]
    python: PathBuf,
}

fn print_findings(findings: &[choreo::Finding]) -> (usize, usize) {
    let errors = findings.iter().filter(|f| f.severity == Severity::Error).count();
    for f in findings {
        outln!("{f}");
    }
    (errors, findings.len() - errors)
}

pub fn check(a: CheckArgs) -> anyhow::Result<bool> {
    let c = choreo::load(&a.file)?;
    let findings = choreo::validate(&c);
    let (errors, warnings) = print_findings(&findings);
    outln!(
        "{}: {} tracks, {} keys, {} s, {} cycles of {:.3} s: {errors} errors, {warnings} warnings",
        a.file.display(),
        c.tracks.len(),
        c.key_count(),
        c.duration_s,
        c.cycles,
        c.period_s()
    );
    Ok(errors == 0)
}

pub fn sample(a: SampleArgs) -> anyhow::Result<()> {
    let c = choreo::load(&a.file)?;
    let s = Sampler::new(&c);
    let times: Vec<f64> = match &a.phase {
        Some(p) => {
            let (cycle, phi) = p
                .split_once(':')
                .ok_or_else(|| anyhow::anyhow!("--phase {p}: expected CYCLE:PHI"))?;
            let cycle: u64 = cycle.trim().parse().with_context(|| format!("--phase {p}: cycle"))?;
            let phi: f64 = phi.trim().parse().with_context(|| format!("--phase {p}: phase"))?;
            if !phi.is_finite() {
                bail!("--phase {p}: the phase must be finite");
            }
            vec![s.time_at_phase(cycle, phi)]
        }
        None if a.at.is_empty() => bail!("give --at T[,T...] or --phase CYCLE:PHI"),
        None => a.at.clone(),
    };
    let mut out = Vec::new();
    for t in times {
        if !t.is_finite() {
            bail!("--at: {t} is not a time");
        }
        let pose = s.pose(t);
        let joints: serde_json::Map<String, serde_json::Value> = s
            .animated()
            .into_iter()
            .map(|j| (j.name().to_string(), serde_json::json!(pose[j.index()])))
            .collect();
        out.push(serde_json::json!({ "t": t, "joints": joints }));
    }
    let value = if out.len() == 1 {
        out.remove(0)
    } else {
        serde_json::Value::Array(out)
    };
    outln!("{}", serde_json::to_string_pretty(&value)?);
    Ok(())
}

pub fn import(a: ImportArgs) -> anyhow::Result<()> {
    if a.list {
        return list_timelines(&a.file);
    }
    let Some(output) = &a.output else {
        bail!("--output is needed to import (or --list to see the timelines)");
    };
    let imported = choregraphe::import_file(&a.file, a.timeline.as_deref())?;
    let c = &imported.choreography;
    for (joint, keys) in &imported.skipped {
        outln!("skipped: {joint} ({keys} keys): not a NAO H25 joint");
    }
    if imported.timelines.len() > 1 {
        outln!("timelines with motion: {}", imported.timelines.join(", "));
    }
    choreo::save(c, output)?;
    let findings = choreo::validate(c);
    let (errors, warnings) = print_findings(&findings);
    outln!(
        "imported {}{} → {}: {} tracks, {} keys, {:.2} s ({errors} errors, {warnings} warnings)",
        a.file.display(),
        imported
            .timeline
            .as_ref()
            .map(|t| format!(" [{t}]"))
            .unwrap_or_default(),
        output.display(),
        c.tracks.len(),
        c.key_count(),
        c.duration_s
    );
    Ok(())
}

/// `chorus import --list`: the timeline tree of a XAR or .crg.
fn list_timelines(path: &std::path::Path) -> anyhow::Result<()> {
    let origin = path.display().to_string();
    let list = choregraphe::list_file(path)?;
    if list.is_empty() {
        outln!("{origin}: no timeline");
    }
    for t in &list {
        outln!(
            "#{:<3} {}{}   {} fps, {:.2} s, {} curves, {} keys{}",
            t.index,
            "  ".repeat(t.depth),
            t.path,
            t.fps,
            t.duration_s,
            t.curves,
            t.keys,
            if t.keys == 0 { " (no motion of its own)" } else { "" }
        );
    }
    Ok(())
}

pub fn export(a: ExportArgs) -> anyhow::Result<()> {
    let c = choreo::load(&a.file)?;
    let (text, warnings) = choregraphe::export_python(&c);
    for w in &warnings {
        outln!("warning: {w}");
    }
    chorus::fsutil::write_atomic(&a.python, text.as_bytes())
        .with_context(|| format!("writing {}", a.python.display()))?;
    outln!("wrote {}", a.python.display());
    Ok(())
}

pub fn make_demo_dance(output: PathBuf) -> anyhow::Result<()> {
    let c = choreo::demo::demo_dance();
    choreo::save(&c, &output)?;
    outln!("wrote {}", output.display());
    Ok(())
}
