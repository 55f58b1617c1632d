//! One module per subcommand, named like the command.

pub mod bench;
pub mod bench_fidelity;
pub mod bench_relay;
pub mod bench_wire;
pub mod decode;
pub mod demo;
pub mod encode;
pub mod eval;
pub mod export_fap;
pub mod init;
pub mod init_eval;
pub mod lips;
pub mod mesh;
pub mod render;
pub mod room;
pub mod send;
pub mod serve;
pub mod token;
pub mod track;
pub mod view;
