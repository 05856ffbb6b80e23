//! Integration tests of the assemble area.

mod decisions;
mod exact;
mod gaps;
mod noisy;
mod observe;
