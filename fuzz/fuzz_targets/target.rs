#![no_main]
// The `target` reader (twolayer_fuzz::target): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::target(data));
