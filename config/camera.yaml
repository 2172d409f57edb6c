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
