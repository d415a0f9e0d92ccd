//! Vision models for camera frames, written once for the weights (frames ->
//! features -> GSR) and for image policies: frame preparation
//! ([`preprocess`]), pretrained ResNets and DINOv2 ViTs read from weight
//! files ([`resnet`], [`vit`]; on the CPU they embed through their own
//! inference paths, which share [`inference`]'s pieces),
//! a small convolutional encoder trained on the dataset itself
//! ([`conv`]), the time-contrastive objective that trains it and the
//! paper's adapter ([`contrastive`]), and any of these encoders frozen in
//! front of a policy ([`frozen`]).

pub mod contrastive;
pub mod conv;
mod elementwise;
pub mod frozen;
mod inference;
pub mod preprocess;
pub mod pretrained;
pub mod resnet;
pub mod vit;
