//! libFuzzer driver of `ropeline_fuzz_targets::shard_file`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| ropeline_fuzz_targets::shard_file(data));
