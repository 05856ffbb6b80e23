//! Integration tests of the train area.

mod geo_gpu;
mod mono_room;
mod poses;
mod rgb_loss_gpu;
mod trainer;
