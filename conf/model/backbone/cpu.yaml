# CPU default: a narrow VGG-style trunk (BatchNorm) to stride 8, then stride-2 extra source maps.
preset: cpu
name: narrow_vgg
trunk_layers: [[16, 2], [32, 2], [32, 1], [64, 2], [64, 1]]   # (channels, stride) of 3x3 conv+BN+ReLU: stride 8
num_extra: 3                              # source maps after the decoder's: stride 16, 32, 64
extra_channels: 64
l2norm: false
default_boxes:                            # one aspect-ratio list per source map (4 here)
  aspect_ratios: [[2], [2, 3], [2, 3], [2]]
  min_ratio: 0.1                          # box sizes as fractions of sqrt(W*H), linear over the maps
  max_ratio: 0.6
  square_pixels: true                     # nominal aspect ratios in pixels on non-square inputs
