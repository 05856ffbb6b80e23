//! The `topogs` binary: parses arguments and hands over to the library's CLI layer.

fn main() -> std::process::ExitCode {
    topogs::cli::main()
}
