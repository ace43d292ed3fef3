//! The study's stages, registered with the pipeline runner in data-flow order.
