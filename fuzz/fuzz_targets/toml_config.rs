#![no_main]
// The `toml_config` reader (twolayer_fuzz::toml_config): any input may be refused with an error, none may panic or hang.
libfuzzer_sys::fuzz_target!(|data: &[u8]| twolayer_fuzz::toml_config(data));
