use clap::Parser;

fn main() {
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
