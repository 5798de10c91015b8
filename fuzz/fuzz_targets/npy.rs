#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| tilt3d_fuzz_harness::npy(data));
