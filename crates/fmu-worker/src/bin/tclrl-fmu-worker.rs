//! The FMU isolation worker as a binary of its own (see the `fmu-worker`
//! crate): started by a parent with the path of its socket, never by hand.

fn main() -> std::process::ExitCode {
    fmu_worker::worker_main(std::env::args_os().skip(1))
}
