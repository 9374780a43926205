# The paper's auto-encoder at 1/8 width (64, 32, 16, 8, 32 | 32, 8, 16, 32, trunk) with BatchNorm and shortcuts, for CPU.
preset: cpu
encoder_channels: [512, 256, 128, 64, 256]
decoder_channels: [256, 64, 128, 256, 512]
width: 0.125
kernel_size: 5
batch_norm: true
residual: true           # shortcuts around the stride-1 layers (not in the paper; see autoencoder.py)
