//! The end-to-end tests: real processes, real iceoryx2, SQLite on disk,
//! a browser for the live map. One test binary, not one per file (as
//! ripgrep does): each would link the same dependencies again.

mod common;

mod cli;
mod export;
mod probe;
mod run;
mod supervisor;
mod web;
