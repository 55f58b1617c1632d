//! One module per subcommand, named like the command.

pub mod bench;
pub mod bench_fidelity;
pub mod bench_lipsync;
pub mod bench_relay;
pub mod bench_wire;
pub mod call;
pub mod decode;
pub mod demo;
pub mod encode;
pub mod eval;
pub mod export_fap;
pub mod init;
pub mod init_eval;
pub mod lips;
pub mod live;
pub mod mesh;
pub mod render;
pub mod room;
pub mod send;
pub mod serve;
pub mod token;
pub mod track;
pub mod track_train;
pub mod view;

/// A bar for long work over `len` items: drawn on a terminal only (indicatif
/// hides it when stderr is a file or a pipe), so logs stay clean.
pub fn progress_bar(len: usize, what: &str, unit: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len as u64);
    let template = format!("{what} {{bar:40}} {{pos}}/{{len}} {unit} {{msg}} {{elapsed}}");
    bar.set_style(
        indicatif::ProgressStyle::with_template(&template)
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}
