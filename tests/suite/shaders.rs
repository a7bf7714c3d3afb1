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
        let module = naga::front::wgsl::parse_str(&src)
            .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&src)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.emit_to_string(&src)));
        assert!(!module.entry_points.is_empty(), "{}: no entry point", path.display());
        checked.push(
            path.file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default(),
        );
    }
    checked.sort();
    assert_eq!(checked, vec!["blit.wgsl", "scene.wgsl"]);
}

#[test]
fn a_broken_shader_is_caught() {
    // The check above would see this: an undefined name.
    let src = "@fragment fn f() -> @location(0) vec4<f32> { return colour; }";
    let parsed = naga::front::wgsl::parse_str(src);
    let valid = parsed.as_ref().ok().map(|m| {
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::default(),
        )
        .validate(m)
        .is_ok()
    });
    assert!(parsed.is_err() || valid == Some(false));
}
