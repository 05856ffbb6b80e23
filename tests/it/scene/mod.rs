//! Integration tests of the scene area.

mod export;
mod ground_truth;
mod keyframes;
mod measure;
mod random_rooms;
mod realdata;
mod roundtrip;
mod sensor_noise;
