#![no_main]
// The `obj` reader (twolayer_fuzz::obj): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::obj(data));
