//! The `gazemap` command-line tool: parses the command line, runs the subcommand and turns
//! errors into messages and exit codes. All the work lives in the library crates; this binary
//! is glue (argument parsing, file paths, progress and terminal output).
//!
//! Exit codes: 0 success; 1 failure (an I/O error, a computation that failed); 2 bad input or
//! usage (a malformed file, an invalid argument); 130 interrupted (SIGINT, SIGTERM, SIGHUP).

use std::io::Write;
use std::process::ExitCode;

use clap::Parser;

mod cli;
mod cmd;
mod exit;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    // SIGINT, SIGTERM, SIGHUP: remove the outputs being written, then exit 130 (128 + SIGINT),
    // so an interrupted run leaves neither a temporary file nor a partial set of outputs.
    let _ = ctrlc::set_handler(|| {
        let n = gazemap_formats::remove_temporary_files();
        let _ = writeln!(
            std::io::stderr(),
            "\ninterrupted: {n} unfinished output file(s) removed, nothing written"
        );
        std::process::exit(i32::from(exit::INTERRUPTED));
    });
    match run(args) {
        Ok(code) => code,
        Err(err) => {
            if exit::is_broken_pipe(&err) {
                return ExitCode::SUCCESS;
            }
            let mut stderr = std::io::stderr().lock();
            let _ = writeln!(stderr, "error: {err}");
            for cause in err.chain().skip(1) {
                let _ = writeln!(stderr, "  caused by: {cause}");
            }
            exit::code_for(&err)
        }
    }
}

fn run(args: cli::Cli) -> anyhow::Result<ExitCode> {
    match args.command {
        cli::Command::Formats(cli::FormatsArgs {
            command: cli::FormatsCommand::Check(check),
        }) => cmd::formats::check(&check),
        cli::Command::Gpr(gpr) => cmd::gpr::run(&gpr),
        cli::Command::Demo(args) => cmd::study::demo(&args),
        cli::Command::Simulate(args) => cmd::simulate::simulate(&args),
        cli::Command::Evaluate(args) => cmd::study::evaluate(&args),
        cli::Command::Train(args) => cmd::study::train(&args),
        cli::Command::Predict(args) => cmd::predict::predict(&args),
        cli::Command::Attend(args) => cmd::attend::attend(&args),
        cli::Command::EvaluateAttention(args) => cmd::attend_eval::evaluate_attention(&args),
        cli::Command::Render(args) => cmd::render::render(&args),
        cli::Command::Tags(cmd::vision::TagsArgs {
            command: cmd::vision::TagsCommand::Detect(detect),
        }) => cmd::vision::tags_detect(&detect),
        cli::Command::Headpose(headpose) => cmd::vision::headpose(&headpose),
        cli::Command::Calibrate(cmd::calibrate::CalibrateArgs { command }) => match command {
            cmd::calibrate::CalibrateCommand::Markers(args) => cmd::calibrate::markers(&args),
            cmd::calibrate::CalibrateCommand::Headband(args) => cmd::calibrate::headband(&args),
        },
        cli::Command::Import(args) => cmd::import::import(&args),
    }
}
