//! ingest (see docs/ARCHITECTURE.md): Instron exports; Fukuchi participant table
//! and tracking files.

pub mod instron;
