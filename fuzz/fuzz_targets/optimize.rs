//! `Optimizer::optimize` and `optimize_frames` on drawn problems, configurations and scorer
//! behaviours (see `toad_fuzz::optimize`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| toad_fuzz::optimize(data));
