#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| pmsm_fuzz::frames::check_decode(
    &pmsm_fuzz::frames::raw_frame_from_bytes(data)
));
