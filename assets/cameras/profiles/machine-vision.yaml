# A global-shutter machine-vision camera: a Sony IMX273 (1440x1080, 3.45 um) in a USB3 camera such as a FLIR
# Blackfly S BFS-U3-16S2M, mono, 2x2 binned to 720x540 and used at 640x480; lit lab (1000 lux).
# Sensor numbers: the camera maker's EMVA 1288 summary for the IMX273 (recalled, not re-checked here:
# QE about 0.65 at 525 nm, temporal dark noise 2.2 e-, saturation capacity 10.5 ke-).
name: machine-vision
exposure:
  time_s: 0.003            # a fixed, short exposure chosen for moving robots (no auto-exposure)
shutter:
  line_delay_s: 0.0        # global shutter (the IMX273 is a Pregius global-shutter sensor)
motion:
  subframe_px: 0.5
  max_subframes: 48
sensor:
  # derived: 1000 lux on white paper (0.8): 255 cd/m^2; at f/4 (0.9): pi * 255 * 0.9 / (4 * 16) = 11 lux;
  # binned 6.9 um pixel (47.6e-12 m^2): 11 * 4.1e15 * 47.6e-12 = 2.2e6 photons/s; QE 0.65 (mono)
  white_e_per_s: 1.4e+6
  full_well_e: 10500       # EMVA 1288 saturation capacity (above); binning sums 4 pixels but the camera
                           # averages them, so the well stays one pixel's
  read_noise_e: 2.2        # EMVA 1288 temporal dark noise (above)
  gain_dn_per_e: 0.78      # derived: 12-bit (4095 DN) at 5250 e- (6 dB analog gain over unity-at-full-well)
  black_level_dn: 0        # black level subtracted on the camera
  adc_bits: 12             # the IMX273's 12-bit mode
  vignetting: 0.1          # a machine-vision C-mount lens on a 1/2.9" sensor: relative illumination ~90 %
optics:
  f_number: 4.0            # a C-mount lens stopped down for depth of field
  focus_m: 1.0
  pixel_pitch_m: 6.9e-6    # 3.45 um (IMX273 datasheet), binned 2x2
output:
  bayer: false             # mono sensor
  gamma: 1.0               # linear output (machine-vision default)
  jpeg_quality: null       # raw frames over USB3
  downsample: 1
