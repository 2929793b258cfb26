#![no_main]
// The `glb` reader (twolayer_fuzz::glb): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::glb(data));
