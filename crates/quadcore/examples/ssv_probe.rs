//! Speed probe of the mixed-mu bounds: `cargo run --release -p quadcore --example ssv_probe`.
use nalgebra::DMatrix;
use quadcore::analysis::ssv::{ssv, Block, BlockKind, Structure, C64};
use quadcore::sim::rng::Rng;
use std::time::Instant;

fn main() {
    let s = Structure::new(&[
        Block {
            kind: BlockKind::Real,
            size: 1,
        },
        Block {
            kind: BlockKind::Full,
            size: 1,
        },
        Block {
            kind: BlockKind::Full,
            size: 2,
        },
    ])
    .unwrap();
    let mut rng = Rng::new(1);
    let ms: Vec<DMatrix<C64>> = (0..400)
        .map(|_| DMatrix::from_fn(4, 4, |_, _| C64::new(rng.normal(), rng.normal())))
        .collect();
    let t = Instant::now();
    let pts = ssv(&ms, &s).unwrap();
    let dt = t.elapsed().as_secs_f64();
    let gap = pts
        .iter()
        .map(|p| 1.0 - p.lower / p.upper)
        .fold(0.0, f64::max);
    println!(
        "{} matrices: {:.2} ms each, worst gap {gap:.3}",
        ms.len(),
        dt * 1e3 / ms.len() as f64
    );
}
