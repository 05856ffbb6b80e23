//! Integration tests of the eval area.

mod known_answers;
mod observed;
mod synthetic;
