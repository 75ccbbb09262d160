//! libFuzzer driver of `ropeline_fuzz_targets::mcap_log`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| ropeline_fuzz_targets::mcap_log(data));
