//! `cargo bench --bench step [-- --full]`: the same ladder as `ellipdem bench`
//! (particle-steps per second against N, contacts per particle, adapter), through
//! the same code. No assertions: speed is measured, never tested.

fn main() {
    let full = std::env::args().any(|a| a == "--full");
    let mut rows = Vec::new();
    for (shape, scene, n) in ellipdem::bench::ladder(!full, if full { 100_000 } else { 10_000 }) {
        let steps = ellipdem::bench::steps_for(n, !full);
        match ellipdem::bench::bench_row(
            ellipdem::bench::BenchBackend::Cpu,
            shape,
            scene,
            n,
            5,
            steps,
        ) {
            Ok(row) => rows.push(row),
            Err(e) => eprintln!("{shape:?} {scene:?} N={n}: {e}"),
        }
    }
    println!("{}", ellipdem::bench::table(&rows));
}
