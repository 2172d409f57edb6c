# sim_camera (ptpnet_ros.sim_camera.SimCameraConfig): a simulated D435 publishing the three
# realsense2_camera topics, and the scene on /sim/scene. Service ~/reset draws a new scene.
sim_camera:
  ros__parameters:
    fps: 30.0
    # Evaluation shoes only: the held-out instances and the held-out family of
    # config/dataset.yaml's default splits, and the real scans.
    shoes: [high_heel_100, pump_100, sneaker_100, boot_100, loafer_100, high_heel_101,
            pump_101, sneaker_101, oxford_000, oxford_001, oxford_002, oxford_003,
            11pro_SL_TRX_FG, adizero_F50_TRX_FG_LEA]
    seed: 0
    distractors: 0
    # Where shoes are placed (the shoe origin, metres, base_link; yaw uniform): within the
    # UR5's reach for the whole pick. The pick starts 15 cm behind the heel and 25 cm up, which
    # the arm cannot reach beyond ~0.77 m from its base: with x up to 0.65 m, 13 % of the
    # placements could not be picked by any trajectory (1 % with 0.50 m; test_perception_nodes).
    workspace_x: [0.35, 0.50]
    workspace_y: [-0.2, 0.2]
    # Fraction of config/camera.yaml's 640x480. 0.5 = 320x240: the resolution the networks
    # were trained and evaluated at, and a quarter of the bytes through every node of the chain
    # (on the 2-core machine 640x480 doubles the image -> trajectory latency). A RealSense does
    # the same with rgb_camera.color_profile:=320x240x30 and align_depth.enable:=true (depth is
    # aligned to the colour image's size). The nodes take any size.
    image_scale: 0.5
    depth_noise: true
    depth_scale: 0.001          # metres per 16UC1 unit
    frame_id: camera_color_optical_frame
    calibration_path: ""        # empty: config/calibration.yaml
    camera_path: ""             # empty: config/camera.yaml
    render_threads: 1
    noise_pool: 8               # noisy depth images per scene, published in turn; 0 = fresh each frame
