#![no_main]
// The `safetensors` reader (twolayer_fuzz::safetensors): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::safetensors(data));
