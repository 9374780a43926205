# CPU default: the paper's layers at 1/8 width (32 filters, 128 in the 13x13-extent layer).
preset: cpu
hidden: 256
num_convs: 7
kernel_size: 5
wide: 1024
wide_kernel: dilated   # dilated | dense
width: 0.125
batch_norm: false
residual: true         # predict F_{t+Δ} − F_t (not in the paper; without it r loses to no motion, see README)
motion: true           # the older frames as their changes to the newest, F_t - F_{t-j} (not in the paper)
frame_channels: 8      # one 1x1 conv shared by the older frames: K=10 feeds 32 + 9*8, not 320, channels (not in the paper)
history_init: zero     # the first layer starts blind to the older frames: r starts as K=1 (not in the paper)
