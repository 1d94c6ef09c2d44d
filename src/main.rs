use clap::Parser;

fn main() {
    refuse_a_cpu_this_build_cannot_run_on();
    // First, while this is the only thread.
    ellipdem::cli::provide_runtime_dir();
    let cli = ellipdem::cli::Cli::parse();
    if let Err(e) = ellipdem::cli::run(cli) {
        eprintln!("error: {e}");
        std::process::exit(match e {
            ellipdem::Error::Config { .. } | ellipdem::Error::Input { .. } => 2,
            // 128 + SIGINT, as shells report a run stopped by Ctrl-C.
            ellipdem::Error::Interrupted { .. } => 130,
            _ => 1,
        });
    }
}

/// A build for x86-64-v3 (`.cargo/config.toml`) would stop on the first AVX2 or FMA
/// instruction of a CPU without them, with no word of why: say so and how to rebuild.
fn refuse_a_cpu_this_build_cannot_run_on() {
    #[cfg(all(
        target_arch = "x86_64",
        target_feature = "avx2",
        target_feature = "fma"
    ))]
    if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"))
    {
        eprintln!(
            "error: this ellipdem was built for x86-64-v3 (AVX2 and FMA), which this CPU lacks; \
             rebuild it for the baseline with RUSTFLAGS=\"-C target-cpu=x86-64\" cargo build --release"
        );
        std::process::exit(2);
    }
}
