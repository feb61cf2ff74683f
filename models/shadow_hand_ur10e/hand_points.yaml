# Points on the right Shadow Hand used by synthesis (contact candidates) and by the diffusion
# sampler (keypoints), in link frames, metres. Surface points and collision spheres are not
# listed here: mgdrake.hand derives them from the URDF's collision capsules and boxes.
#
# Finger links extend along +z and flex about +x, curling toward -y, so their palmar side
# is -y. The thumb's middle and distal links flex about +y with negative angles: their pad
# faces -x.

# 31 keypoints (paper Sec. II-B): 6 on the palm, 5 on each digit (three link origins, the
# tip and the distal pad).
keypoints:
  - [palm, [0.043, -0.0111, 0.087]]
  - [palm, [-0.021, -0.0111, 0.087]]
  - [palm, [0.043, -0.0111, -0.011]]
  - [palm, [-0.021, -0.0111, -0.011]]
  - [palm, [0.011, -0.0111, 0.038]]
  - [palm, [0.011, 0.0111, 0.038]]
  - [ffproximal, [0, 0, 0]]
  - [ffmiddle, [0, 0, 0]]
  - [ffdistal, [0, 0, 0]]
  - [ffdistal, [0, 0, 0.03105]]
  - [ffdistal, [0, -0.00705, 0.012]]
  - [mfproximal, [0, 0, 0]]
  - [mfmiddle, [0, 0, 0]]
  - [mfdistal, [0, 0, 0]]
  - [mfdistal, [0, 0, 0.03105]]
  - [mfdistal, [0, -0.00705, 0.012]]
  - [rfproximal, [0, 0, 0]]
  - [rfmiddle, [0, 0, 0]]
  - [rfdistal, [0, 0, 0]]
  - [rfdistal, [0, 0, 0.03105]]
  - [rfdistal, [0, -0.00705, 0.012]]
  - [lfproximal, [0, 0, 0]]
  - [lfmiddle, [0, 0, 0]]
  - [lfdistal, [0, 0, 0]]
  - [lfdistal, [0, 0, 0.03105]]
  - [lfdistal, [0, -0.00705, 0.012]]
  - [thproximal, [0, 0, 0]]
  - [thmiddle, [0, 0, 0]]
  - [thdistal, [0, 0, 0]]
  - [thdistal, [0, 0, 0.03518]]
  - [thdistal, [-0.00918, 0, 0.013]]

# Contact-candidate regions (contact sites). On a capsule link, a site is a point on the
# capsule's axis at the given fraction of its length (`tip: true` adds the far cap's centre),
# written here as the point one radius away on the `palmar` side, rotated by `angles`
# (degrees) about the axis from `palmar` toward `axis x palmar`. A capsule contact rolls: its
# contact point is the capsule's surface point nearest the object (the axis point minus one
# radius along the object's normal), so pads and sides are the same site and one angle (0)
# suffices. On the palm, points are listed with their outward normal and do not roll.
contact_regions:
  - {link: ffproximal, palmar: [0, -1, 0], axial: [0.2, 0.5, 0.8], angles: [0]}
  - {link: ffmiddle, palmar: [0, -1, 0], axial: [0.3, 0.75], angles: [0]}
  - {link: ffdistal, palmar: [0, -1, 0], axial: [0.25, 0.75], angles: [0], tip: true}
  - {link: mfproximal, palmar: [0, -1, 0], axial: [0.2, 0.5, 0.8], angles: [0]}
  - {link: mfmiddle, palmar: [0, -1, 0], axial: [0.3, 0.75], angles: [0]}
  - {link: mfdistal, palmar: [0, -1, 0], axial: [0.25, 0.75], angles: [0], tip: true}
  - {link: rfproximal, palmar: [0, -1, 0], axial: [0.2, 0.5, 0.8], angles: [0]}
  - {link: rfmiddle, palmar: [0, -1, 0], axial: [0.3, 0.75], angles: [0]}
  - {link: rfdistal, palmar: [0, -1, 0], axial: [0.25, 0.75], angles: [0], tip: true}
  - {link: lfproximal, palmar: [0, -1, 0], axial: [0.2, 0.5, 0.8], angles: [0]}
  - {link: lfmiddle, palmar: [0, -1, 0], axial: [0.3, 0.75], angles: [0]}
  - {link: lfdistal, palmar: [0, -1, 0], axial: [0.25, 0.75], angles: [0], tip: true}
  - {link: thproximal, palmar: [0, -1, 0], axial: [0.3, 0.7], angles: [0]}
  - {link: thmiddle, palmar: [-1, 0, 0], axial: [0.3, 0.75], angles: [0]}
  - {link: thdistal, palmar: [-1, 0, 0], axial: [0.25, 0.75], angles: [0], tip: true}
  - link: palm
    normal: [0, -1, 0]
    points:
      - [0.035, -0.0111, 0.075]
      - [0.011, -0.0111, 0.075]
      - [-0.013, -0.0111, 0.075]
      - [0.035, -0.0111, 0.040]
      - [0.011, -0.0111, 0.040]
      - [-0.013, -0.0111, 0.040]
      - [0.035, -0.0111, 0.005]
      - [0.011, -0.0111, 0.005]
      - [-0.013, -0.0111, 0.005]
