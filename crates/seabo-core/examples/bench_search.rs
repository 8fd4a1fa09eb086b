//! Times the exact backends on raw key files: `cargo run --release -p seabo-core --example
//! bench_search -- EXPERT.bin QUERIES.bin WIDTH [BACKEND...] [--repeat N]` (row-major f64 files,
//! e.g. `numpy.ndarray.tofile`). Checks every backend against the first one.

use std::time::Instant;

use seabo_core::{ExpertIndex, SeaboConfig, SearchBackend};

fn read(path: &str) -> Vec<f64> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    bytes.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap())).collect()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut repeat = 3;
    let mut pos = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        if a == "--repeat" {
            repeat = it.next().expect("--repeat N").parse().unwrap();
        } else {
            pos.push(a.clone());
        }
    }
    let (expert, queries, width) = (read(&pos[0]), read(&pos[1]), pos[2].parse::<usize>().unwrap());
    let backends: Vec<SearchBackend> = if pos.len() > 3 {
        pos[3..].iter().map(|b| b.parse().unwrap()).collect()
    } else {
        vec![SearchBackend::Brute, SearchBackend::Pca]
    };
    println!("expert {} x {width}, queries {}", expert.len() / width, queries.len() / width);
    let mut reference: Option<Vec<f64>> = None;
    for backend in backends {
        let t = Instant::now();
        let index = ExpertIndex::new(&expert, width, 3, SeaboConfig { backend, ..SeaboConfig::default() }).unwrap();
        let build = t.elapsed().as_secs_f64();
        let mut best = f64::INFINITY;
        let mut d = vec![];
        for _ in 0..repeat {
            let t = Instant::now();
            d = index.distances(&queries).unwrap();
            best = best.min(t.elapsed().as_secs_f64());
        }
        let err = reference
            .as_ref()
            .map_or(0.0, |r| r.iter().zip(&d).map(|(a, b)| (a - b).abs() / a.max(1e-300)).fold(0.0, f64::max));
        println!(
            "{backend:>8}: build {build:.4} s, query best of {repeat} {best:.4} s, max rel diff vs first {err:.2e}"
        );
        let singles = (queries.len() / width).min(200_000);
        let t = Instant::now();
        let mut sum = 0.0;
        for i in 0..singles {
            sum += index.reward_one(&queries[i * width..(i + 1) * width]).unwrap();
        }
        let per = t.elapsed().as_secs_f64() / singles as f64;
        println!("{backend:>8}: reward_one {:.3} us per query ({singles} one at a time, checksum {sum:.3})", per * 1e6);
        if reference.is_none() {
            reference = Some(d);
        }
    }
}
