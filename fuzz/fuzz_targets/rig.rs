#![no_main]
// The `rig` reader (twolayer_fuzz::rig): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::rig(data));
