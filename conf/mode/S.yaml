# Stereo pairs: the other camera with known extrinsics; metric depth, no pose network.
name: S
source_ids: ["s"]
median_scaling: false
pose_net: null
