#![no_main]
// The `weights` reader (twolayer_fuzz::weights): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::weights(data));
