# Paper: VGG16 to relu4_3 (ImageNet weights when torchvision's file is on disk; else random, said in the log),
# then torchvision's SSD300 layers after conv4_3 (pool4, conv5_x, fc6 dilated, fc7, conv8_2..conv11_2).
preset: paper
name: vgg16
pretrained: true           # use ImageNet weights if found: weights_path, else the torch hub cache
weights_path: null         # path to torchvision's vgg16-397923af.pth (VGG16_Weights.IMAGENET1K_V1)
l2norm_scale: 20.0         # SSD's L2Norm on the first source (the decoder output standing in for conv4_3)
default_boxes:
  aspect_ratios: [[2], [2, 3], [2, 3], [2, 3], [2], [2]]   # the authors' (and SSD's)
  scales: [0.1, 0.2, 0.37, 0.54, 0.71, 0.88, 1.05]          # Caffe SSD min_ratio 20 / max_ratio 90
  square_pixels: true
