//! The `lighthoused` binary: parse the command line, install logging, run the daemon.
fn main() {
    eprintln!("lighthoused: not built yet");
    std::process::exit(1);
}
