# Intel RealSense D435 colour stream at 640x480 (depth aligned to colour), as realsense2_camera
# reports it in camera_info. Pixel (0, 0) is the centre of the top-left pixel (OpenCV).
model: realsense_d435_color
frame_id: camera_color_optical_frame
width: 640
height: 480
fx: 615.96
fy: 616.12
cx: 321.53
cy: 240.09

# D435 depth error model (ptpnet_core.depth_model.DepthNoiseModel). sigma(z) = sigma_1m_m * z^2
# at reference_width_px, scaled by reference_width_px / width (coarser disparity grid at lower
# resolution): 3.6 mm at 1 m for 848 px is about 4.8 mm at 640 px.
depth_noise:
  sigma_1m_m: 0.0036
  reference_width_px: 848
  quantisation_m: 0.001
  min_range_m: 0.11
  max_range_m: 3.0
  max_incidence_deg: 80.0
  edge_jump_fraction: 0.03
  edge_width_px: 1
  dropout_prob: 0.002
