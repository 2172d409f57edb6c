# The UNet's fourth run (config/train_unet_far_cpu.yaml): config/augment_unet.yaml with the
# re-capture shift along the optical axis moved toward far shoes. Measured on 100 held-out
# scenes of `ptpnet eval` (shipped UNet, 2026-12-18): mean IoU 0.949 for shoes 0.55-0.70 m from
# the camera, 0.873 at 0.70-0.85 m and 0.666 beyond; the rig sees every shoe from 0.65 m, and a
# shift drawn from [-0.2, 0.4] m left far views rare.
view:
  enabled: true
  max_theta_deg: 15.0
  max_phi_deg: 20.0
  dz_min_m: 0.0          # from the rig's 0.65 m outward
  dz_max_m: 0.4
  z_min_m: 0.4
  z_max_m: 1.0
  margin_px: -40.0
  max_attempts: 20
  image_model: paper
segmentation:
  enabled: false
  morph_prob: 0.5
  max_morph_px: 3
  jitter_prob: 0.5
  jitter_px: 3.0
  jitter_scale_px: 12.0
  blob_prob: 0.3
  max_blobs: 3
  blob_radius_px: [2.0, 8.0]
