//! The Choregraphe behavior.xar importer on any text, with no timeline
//! named and with one.
#![no_main]

use chorus::choreo::choregraphe::import_xar;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let _ = import_xar(text, "fuzz.xar", None);
    let _ = import_xar(text, "fuzz.xar", Some("Timeline"));
});
