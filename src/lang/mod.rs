//! The pipeline-program language (front end).
