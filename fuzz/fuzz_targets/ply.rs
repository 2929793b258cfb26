#![no_main]
// The `ply` reader (twolayer_fuzz::ply): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::ply(data));
