//! Every WGSL shader in shaders/ parses and validates with naga (the
//! compiler wgpu itself uses), so a broken shader fails here, not at startup.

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
