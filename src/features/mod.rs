//! Geometry features, the neural operator's input (DESIGN.md §3; channel list in
//! docs/features.md). Computed on the voxelized city in the reference-wind frame.
//! (being written)

/// Version of the channel list, order, units and normalization. Trained weights record it and
/// the model loader refuses a mismatch.
pub const FEATURES_VERSION: &str = "gw-features-v1";

/// Channel names in order; see docs/features.md.
pub const CHANNELS: [&str; 17] = [
    "occupancy",
    "sdf",
    "height",
    "mddf_h_c0",
    "mddf_h_c1",
    "mddf_h_s1",
    "mddf_h_c2",
    "mddf_h_s2",
    "mddf_h_c3",
    "mddf_h_s3",
    "mddf_v_c0",
    "mddf_v_c1",
    "mddf_v_s1",
    "mddf_v_c2",
    "mddf_v_s2",
    "mddf_v_c3",
    "mddf_v_s3",
];

pub const N_CHANNELS: usize = CHANNELS.len();
