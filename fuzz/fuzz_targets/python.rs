//! The importer of Choregraphe's Python export on any text.
#![no_main]

use chorus::choreo::choregraphe::import_python;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let _ = import_python(text, "fuzz.py", "fuzz");
});
