# Simulated data-capture rig (ptpnet_core.rig.RigConfig), after the paper's set-up: a turntable
# carrying the shoe, three RealSense cameras at different elevations around it, 72 stops of 5
# degrees: 216 views per shoe.
elevations_deg: [20.0, 40.0, 60.0]   # camera elevation above the turntable plane, one per camera
azimuths_deg: [0.0, 120.0, 240.0]    # camera azimuth about the turntable axis, one per camera
distance_m: 0.65                     # camera centre to look-at point (paper: 55-65 cm); 0.6 m
                                     # clips the top of the tallest boots (0.25 m) at 60 deg
target_height_m: 0.06                # look-at point above the turntable centre (mid boot height)
stops: 72                            # turntable stops per revolution
step_deg: 5.0                        # turntable rotation between stops
png_compression: 1                   # cv2.IMWRITE_PNG_COMPRESSION for the written images (0-9)
