//! Integration tests of the init area.

mod priors;
mod result;
mod scenes;
mod sensor;
