# Per-ping acoustic parameters: centre frequency (Hz), sound speed (m/s), and per-beam
# -3 dB beam widths (rad), which may be empty.
float32 frequency
float32 sound_speed
float32[] tx_beamwidths
float32[] rx_beamwidths
