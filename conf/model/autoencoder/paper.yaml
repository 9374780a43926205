# The paper's auto-encoder (§III-B): 5x5 kernels, no pooling, stride 2 in the last encoder conv.
preset: paper
encoder_channels: [512, 256, 128, 64, 256]
decoder_channels: [256, 64, 128, 256, 512]   # the last always restores the trunk's channel count
width: 1.0
kernel_size: 5
batch_norm: false
residual: false
