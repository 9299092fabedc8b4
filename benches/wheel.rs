//! The wheel monitor's cost: one block analysed (autocorrelation over the circumference
//! search, two synchronous averages, 40 harmonics), and what that is of a core at the load
//! point of `benches/pipeline.rs` (8 channels, 33 m/s). `cargo bench --bench wheel`.

use axlewatch::wheel::{analyse, BLOCK_M, GRID_M, HOP_M};
use std::time::Instant;

fn main() {
    let n = (BLOCK_M / GRID_M) as usize;
    let mut state = 1u64;
    let block: Vec<f32> = (0..n)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f32 / 2f32.powi(31)) - 0.5
        })
        .collect();
    let rounds = 7;
    let mut per_block = Vec::new();
    for _ in 0..rounds {
        let t = Instant::now();
        let k = 20;
        for _ in 0..k {
            std::hint::black_box(analyse(std::hint::black_box(&block), 2.639));
        }
        per_block.push(t.elapsed().as_secs_f64() / k as f64);
    }
    per_block.sort_by(f64::total_cmp);
    let median = per_block[rounds / 2];
    let blocks_per_s = 8.0 * 33.0 / HOP_M;
    println!(
        "one block ({n} points): median {:.2} ms over {rounds} rounds ({:.2}..{:.2}); 8 channels at 33 m/s: {:.2}% of a core",
        1e3 * median,
        1e3 * per_block[0],
        1e3 * per_block[rounds - 1],
        100.0 * median * blocks_per_s
    );
}
