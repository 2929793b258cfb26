#![no_main]
// The `image` reader (twolayer_fuzz::image): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::image(data));
