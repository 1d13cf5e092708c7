#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(
    |input: pmsm_fuzz::frames::AnyAddressedMessage| pmsm_fuzz::frames::check_encode(&input)
);
