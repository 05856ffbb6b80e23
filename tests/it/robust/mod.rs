//! Integration tests of the robust area.

mod bad_input;
mod fuzz_readers;
mod gpu_errors;
