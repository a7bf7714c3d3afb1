//! The .crg reader (an ar archive holding a gzipped tar holding the
//! behavior.xar) on any bytes, and the XAR importer on what it finds.
#![no_main]

use chorus::choreo::choregraphe::{crg_behavior, import_xar};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(xar) = crg_behavior(data, "fuzz.crg") {
        let _ = import_xar(&xar, "fuzz.crg:behavior.xar", None);
    }
});
