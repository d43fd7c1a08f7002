//! Draws the paper's figures of a recording: `cargo run --release -p perch-mcap --example
//! plot -- FILE.mcap OUT_DIR` (the `perch plot` command calls the same function).

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [file, out] = args.as_slice() else {
        eprintln!("usage: plot FILE.mcap OUT_DIR");
        return std::process::ExitCode::from(2);
    };
    match perch_mcap::plot(file.as_ref(), out.as_ref()) {
        Ok(s) => {
            for f in &s.figures {
                println!("{} ({}x{})", f.path.display(), f.width, f.height);
            }
            for (f, why) in &s.skipped {
                println!("skipped {f}: {why}");
            }
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("plot: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
