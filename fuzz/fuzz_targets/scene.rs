//! `Scene::from_bytes`, perception and scoring on arbitrary bytes (see `toad_fuzz::scene`).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| toad_fuzz::scene(data));
