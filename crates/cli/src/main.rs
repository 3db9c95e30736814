//! `lighthouse`: the operator's tools (calibrate, noise, frame, eval, sim, replay, sub, status,
//! decode, view).
use clap::{Parser, Subcommand};
use lighthouse_cli::{calibrate, decode, eval, frame, noise, replay, sim, status, sub, view};

/// Operator tools for the lighthouse tracking system.
#[derive(Parser, Debug)]
#[command(name = "lighthouse", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Calibrate lighthouse poses from recorded angles and OptiTrack ground truth (PnP).
    Calibrate(calibrate::Args),
    /// Measure the angle noise of stations calibrated elsewhere from reference angles in a
    /// window, and write it into their poses file (`angle_noise`).
    Noise(noise::Args),
    /// Choose the world frame (origin and axes: three points, measured with a mote, or a
    /// mocap transform) and rewrite a poses file in it.
    Frame(frame::Args),
    /// Run a tracker over a recording or a simulated scenario and compare it with the truth.
    Eval(eval::Args),
    /// Run the simulator: gateway bytes on a pseudo-terminal, or a scenario to files.
    Sim(sim::Args),
    /// Replay a recording to a serial port or pseudo-terminal as gateway bytes.
    Replay(replay::Args),
    /// Subscribe to a Zenoh key expression and print the samples.
    Sub(sub::Args),
    /// Show running lighthoused daemons at a glance: status, gateways, motes, base stations.
    Status(status::Args),
    /// Decode gateway bytes (a capture file or a serial port) and print the frames.
    Decode(decode::Args),
    /// Serve a live 3D view of the stations and motes in the browser (a Zenoh subscriber).
    View(view::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Calibrate(args) => calibrate::run(args),
        Command::Frame(args) => frame::run(args),
        Command::Noise(args) => noise::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Sim(args) => sim::run(args),
        Command::Replay(args) => replay::run(args),
        Command::Sub(args) => sub::run(args),
        Command::Status(args) => status::run(args),
        Command::Decode(args) => decode::run(args),
        Command::View(args) => view::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("lighthouse: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
