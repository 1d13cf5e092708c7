//! One control period of the plant: `advance_period` + `sample`.
//!
//! Prints the criterion estimate, then a plain timing of a long run and its
//! ratio to the 50 us real-time budget (the emulator must stay well below 1).

mod fixtures;

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use fixtures::{next_vector, running_plant};
use pmsm_core::SAMPLE_PERIOD_S;

fn bench_period(c: &mut Criterion) {
    let mut plant = running_plant();
    let mut k = 0u64;
    c.bench_function("advance_period+sample", |b| {
        b.iter(|| {
            k += 1;
            plant.advance_period(black_box(next_vector(k)));
            black_box(plant.sample())
        })
    });

    // Plain ratio to the real-time budget.
    let periods = 200_000u64;
    let mut plant = running_plant();
    let start = Instant::now();
    for k in 0..periods {
        plant.advance_period(next_vector(k));
        black_box(plant.sample());
    }
    let per_period_s = start.elapsed().as_secs_f64() / periods as f64;
    println!(
        "plant period: {:.0} ns per advance_period+sample = {:.4} of the {:.0} us period",
        per_period_s * 1e9,
        per_period_s / SAMPLE_PERIOD_S,
        SAMPLE_PERIOD_S * 1e6
    );
}

criterion_group!(benches, bench_period);
criterion_main!(benches);
