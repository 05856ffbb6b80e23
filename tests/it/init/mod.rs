//! Integration tests of the init area.

mod poses;
mod priors;
mod result;
mod scenes;
mod sensor;
