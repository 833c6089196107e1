//! Code generated from proto/plpp.proto (package plpp.v1).

#![allow(clippy::all, missing_docs)]

tonic::include_proto!("plpp.v1");

/// The encoded file descriptor set, for server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("plpp_descriptor");
