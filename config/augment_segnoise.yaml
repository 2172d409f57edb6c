# config/augment.yaml with the segmentation-noise augmentation on (config/train_ptpnet_wide_cpu.yaml).
# Training-time augmentation (ptpnet_core.augment.AugmentConfig). Radians are given in degrees
# here; metres; pixels at the dataset's stored resolution.

# The paper's re-capture (Methods, "Data Augmentation"): the sample is seen from a camera C'
# with T_C'C = [Ry(phi) Rx(theta), (0, 0, dz)]. Draws that would push the shoe out of view or
# its origin out of [z_min_m, z_max_m] are rejected and redrawn, at most max_attempts times
# (then the sample is used unaugmented).
view:
  enabled: true
  max_theta_deg: 15.0    # about the camera's x axis: moves the shoe up/down in the image
  max_phi_deg: 20.0      # about the camera's y axis: moves it left/right
  dz_min_m: -0.2         # along the optical axis: negative brings the shoe closer
  dz_max_m: 0.4
  z_min_m: 0.4           # the paper's working band of shoe depths after augmenting
  z_max_m: 1.0
  margin_px: 2.0         # the shoe stays this far inside the image border
  max_attempts: 20
  image_model: paper     # gray image: "paper" (scale and shift) or "homography" (exact rotation)

# Beyond the paper, on here: the mask corrupted the way a segmenter errs (the shipped UNet's
# masks cost the network 15 points of held-out success against the rendered mask).
segmentation:
  enabled: true
  morph_prob: 0.5        # one erosion or dilation of radius 1..max_morph_px
  max_morph_px: 3
  jitter_prob: 0.5       # the boundary moved by a smooth field of up to +-jitter_px
  jitter_px: 3.0
  jitter_scale_px: 12.0  # wavelength of that field along the boundary
  blob_prob: 0.3         # 1..max_blobs discs cut out of the mask
  max_blobs: 3
  blob_radius_px: [2.0, 8.0]

# Rolled shoes (the paper's Experiment 4) need re-rendering: they are made when the dataset is
# generated, by the roll block of config/dataset.yaml.
