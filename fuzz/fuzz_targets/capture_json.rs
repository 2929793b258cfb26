#![no_main]
// The capture folder's JSON readers (twolayer_fuzz::capture_json): any input may be refused with
// an error, none may panic or hang. The fixture capture is made before the first input.
libfuzzer_sys::fuzz_target!(init: twolayer_fuzz::capture_fixture(), |data: &[u8]| twolayer_fuzz::capture_json(data));
