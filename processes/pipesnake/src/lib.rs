//! The `pipesnake` command's library: the supervisor that runs the stack from its systemd unit
//! files, the scenario runner, and the analyses. `main.rs` only maps flags to these calls and
//! errors to exit codes.

#![warn(missing_docs)]

pub mod analyze;
pub mod bench;
pub mod dxl;
pub mod latency;
pub mod loginfo;
pub mod plot;
pub mod replay;
pub mod run;
pub mod supervisor;
pub mod view;
