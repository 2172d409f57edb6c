# The hook tool: a round steel rod bent into an L. From the robot flange a straight shaft runs
# down, a 90-degree bend of constant centreline radius turns it, and a straight finger ends in a
# rounded tip. Everything in metres and radians.
#
# Tool frame E: origin at the catch point, the point of the rod's surface on the inside of the
# bend at the bend's middle (where the material of a lifted shoe comes to rest); x along the
# finger toward its tip; z along the shaft toward the flange; y = z × x.
rod_radius_m: 0.004
# Straight shaft, from the flange face to where the bend starts.
shaft_length_m: 0.18
# Radius of the bend's centreline (must exceed rod_radius_m).
bend_radius_m: 0.013
# Straight finger, from where the bend ends to the centre of its hemispherical tip.
finger_length_m: 0.045
# Spacing of the collision spheres along the centreline (at most rod_radius_m / 2).
sphere_spacing_m: 0.002
# Fixed mount T_flange_E (URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)). The flange's z axis
# points out of the flange, along the shaft toward the tip (along -z of E), and the shaft's top
# end sits at the flange origin. With the geometry above the shaft's top end is, in E,
# p = ((R - r)/sqrt(2) - R, 0, (R - r)/sqrt(2) + shaft_length) (R bend, r rod radius); roll = pi
# maps z of E to -z of the flange, and xyz = -R_flange_E p.
mount:
  xyz: [0.0066360389693, 0.0, 0.1863639610307]
  rpy: [3.141592653589793, 0.0, 0.0]
