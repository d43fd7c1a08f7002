//! `perch-trials` (also `perch trials`): N seeded landings per law through the simulated arena,
//! reported as distributions. See `perch_flight::trials`.

use clap::Parser;
use perch_flight::trials::{run_trials, summarize, table, to_json, write_out, Cli, Trial};
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let trials: Vec<Trial> = cli
        .laws()
        .iter()
        .map(|&l| {
            Trial::new(l, cli.feed_forward, cli.preset)
                .with_turbulence(cli.turbulence)
                .with_carrier(cli.carrier_path, cli.carrier_speed)
        })
        .collect();
    let wall = std::time::Instant::now();
    let runs = run_trials(
        &trials,
        u64::from(cli.runs),
        cli.seed,
        cli.threads as usize,
        cli.calm,
    );
    let sums: Vec<_> = trials
        .iter()
        .zip(&runs)
        .map(|(t, r)| summarize(t, r, cli.seed))
        .collect();
    if cli.json {
        for s in &sums {
            println!("{}", to_json(s));
        }
    } else {
        print!("{}", table(&sums));
    }
    for (t, rs) in trials.iter().zip(&runs) {
        for r in rs {
            if let Some(e) = &r.error {
                eprintln!(
                    "perch-trials: {} run {} (seed {}): {e}",
                    t.law, r.run, r.seed
                );
            }
        }
    }
    let sim: f64 = runs.iter().flatten().map(|r| r.sim_s).sum();
    eprintln!(
        "perch-trials: {} landings ({:.0} s simulated) in {:.1} s wall on {} threads",
        runs.iter().map(Vec::len).sum::<usize>(),
        sim,
        wall.elapsed().as_secs_f64(),
        cli.threads
    );
    if let Some(dir) = &cli.out {
        match write_out(dir, &sums, &runs) {
            Ok(paths) => {
                for p in paths {
                    eprintln!("perch-trials: wrote {}", p.display());
                }
            }
            Err(e) => {
                eprintln!("perch-trials: {e}");
                return ExitCode::from(2);
            }
        }
    }
    ExitCode::SUCCESS
}
