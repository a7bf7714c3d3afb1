//! Every WGSL shader in shaders/ parses and validates with naga (the
//! compiler wgpu itself uses), and defines, for its stage, every entry
//! point the project's pipelines name: a broken or renamed shader fails
//! here, not at startup.

use chorus::render::gpu::{self, entry};

#[test]
fn every_shader_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut checked = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("shaders/") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "wgsl") {
            continue;
        }
        let src = std::fs::read_to_string(&path).expect("read");
        check_wgsl(&src).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        checked.push(
            path.file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default(),
        );
    }
    checked.sort();
    assert_eq!(checked, vec!["blit.wgsl", "scene.wgsl"]);
}

/// The shaders the binary embeds define what its pipelines ask for: each
/// entry point by name, at its stage.
#[test]
fn the_pipelines_entry_points_are_in_their_shaders() {
    use naga::ShaderStage::{Fragment, Vertex};
    for (name, src, wanted) in [
        (
            "scene",
            gpu::SCENE_WGSL,
            vec![
                (entry::VS_CAPSULE, Vertex),
                (entry::FS_CAPSULE, Fragment),
                (entry::VS_FLOOR, Vertex),
                (entry::FS_FLOOR, Fragment),
            ],
        ),
        (
            "blit",
            gpu::BLIT_WGSL,
            vec![(entry::VS_BLIT, Vertex), (entry::FS_BLIT, Fragment)],
        ),
    ] {
        check_wgsl(src).unwrap_or_else(|e| panic!("{name}: {e}"));
        let found = entry_points(src);
        for (point, stage) in wanted {
            assert!(
                found.contains(&(point.to_string(), stage)),
                "{name}.wgsl has no {stage:?} entry point {point}: it has {found:?}"
            );
        }
    }
    // And the check finds a stage mismatch.
    let swapped = "@vertex fn fs_blit() -> @builtin(position) vec4<f32> { return vec4<f32>(0.0); }";
    assert!(!entry_points(swapped).contains(&(entry::FS_BLIT.to_string(), Fragment)));
}

/// Each entry point of a WGSL module with its stage.
fn entry_points(src: &str) -> Vec<(String, naga::ShaderStage)> {
    naga::front::wgsl::parse_str(src)
        .map(|m| m.entry_points.iter().map(|e| (e.name.clone(), e.stage)).collect())
        .unwrap_or_default()
}

/// The check `every_shader_validates` makes of each file: it parses, it
/// validates, and it has an entry point.
fn check_wgsl(src: &str) -> Result<(), String> {
    let module = naga::front::wgsl::parse_str(src).map_err(|e| e.emit_to_string(src))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::default(),
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string(src))?;
    if module.entry_points.is_empty() {
        return Err("no entry point".into());
    }
    Ok(())
}

/// The check itself catches what would break the studio at startup: a
/// shader that names what does not exist, one whose types do not agree, one
/// with nothing to run; and it passes a sound one.
#[test]
fn the_shader_check_catches_broken_shaders() {
    let sound = "@fragment fn f() -> @location(0) vec4<f32> { return vec4<f32>(1.0); }";
    assert_eq!(check_wgsl(sound), Ok(()));
    for (broken, what) in [
        (
            "@fragment fn f() -> @location(0) vec4<f32> { return colour; }",
            "colour",
        ),
        ("@fragment fn f() -> @location(0) vec4<f32> { return 1.0; }", "return"),
        ("fn helper() -> f32 { return 1.0; }", "no entry point"),
    ] {
        let e = check_wgsl(broken).expect_err(broken);
        assert!(e.contains(what), "{broken}: {e}");
    }
}
