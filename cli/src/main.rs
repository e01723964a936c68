//! The `psearch` binary: the library's command line.

fn main() -> std::process::ExitCode {
    psearch::cli::main()
}
