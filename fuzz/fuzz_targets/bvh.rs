#![no_main]
// The `bvh` reader (twolayer_fuzz::bvh): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::bvh(data));
