//! The `chorus` binary: the command-line edge. Errors become `anyhow`
//! messages here; the library below stays typed.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
