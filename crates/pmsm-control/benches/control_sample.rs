//! One full `DriveController::step` (speed estimator + FTC/FTDO + DTC) per
//! iteration, on a sample stream of a motor at 1000 rpm carrying 2 N m,
//! quantised like the wire format. Compare the time with the 50 us period.

mod fixtures;

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

fn bench_step(c: &mut Criterion) {
    let (mut drive, samples) = fixtures::ftc_ftdo_drive();
    let reference = fixtures::steady_reference();
    let mut k = 0usize;
    c.bench_function("drive_step_dtc_FTC+FTDO", |b| {
        b.iter(|| {
            let out = drive.step(black_box(&samples[k]), black_box(&reference));
            k = (k + 1) % samples.len();
            black_box(out)
        })
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
