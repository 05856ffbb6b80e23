//! Integration tests of the train area.

mod geo_gpu;
mod rgb_loss_gpu;
mod trainer;
