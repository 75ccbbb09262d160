//! libFuzzer driver of `ropeline_fuzz_targets::bus_message`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| ropeline_fuzz_targets::bus_message(data));
