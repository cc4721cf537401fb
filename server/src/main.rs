use clap::error::ErrorKind;
use clap::Parser;

fn main() {
    let cli = match envopt::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e)
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) =>
        {
            e.exit()
        }
        Err(e) => {
            // One line: clap's message up to its usage hint.
            let text = e.to_string();
            let line: Vec<&str> = text.lines().map(str::trim).take_while(|l| !l.is_empty()).collect();
            eprintln!("{}", line.join(" "));
            std::process::exit(2);
        }
    };
    // Logs go to stderr, filtered by RUST_LOG (default: envopt at info, everything else at warn).
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,envopt=info"));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if let Err(e) = envopt::cli::run(cli, &mut out) {
        eprintln!("error: {e}");
        std::process::exit(e.exit_code());
    }
}
