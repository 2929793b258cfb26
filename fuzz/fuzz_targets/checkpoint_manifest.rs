#![no_main]
// The `checkpoint_manifest` reader (twolayer_fuzz::checkpoint_manifest): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::checkpoint_manifest(data));
