# A cheap USB webcam (UVC, 640x480 at 30 fps, rolling shutter, MJPEG): fidtrack render --effects webcam
# Each number's source is beside it. "Derived" numbers are worked out in the comment from the ones above.
name: webcam
exposure:
  time_s: 0.012            # start value; auto-exposure steers it (indoor, 30 fps)
  auto:
    target: 0.45           # mean output level (0-1) the AE aims at: UVC webcams settle near mid-grey
    delay_frames: 2        # the AE acts on the statistics of two frames before (ISP pipelining); an estimate
    rate: 0.5              # half the log error corrected per frame; an estimate
    min_s: 1.0e-4
    max_s: 0.033           # no longer than the frame period at 30 fps
shutter:
  line_delay_s: 30.0e-6    # issue 27's target; a VGA sensor at 60 fps reads VGA's 525 lines in 16.7 ms: 32 us
motion:
  subframe_px: 0.5         # the sub-frame spacing of the blur integral (see docs/methods.md, CE-1)
  max_subframes: 48
sensor:
  # derived: 400 lux office light on white paper (reflectance 0.8): luminance 400 * 0.8 / pi = 102 cd/m^2;
  # on the sensor at f/2 (lens transmission 0.9): pi * 102 * 0.9 / (4 * 2^2) = 18 lux; 1 lux at 555 nm is
  # 4.1e15 photons/(s m^2); a 2.8 um pixel (7.8e-12 m^2): 5.8e5 photons/s; QE times the colour filter 0.35
  white_e_per_s: 2.0e+5
  full_well_e: 6000        # small-pixel (2-3 um) CMOS: 4-7 ke- (R. N. Clark, clarkvision.com sensor summary)
  read_noise_e: 5.0        # the same summary: read noise 2-15 e- in consumer sensors; a cheap one's middle
  gain_dn_per_e: 0.17      # derived: the 10-bit ADC's 1023 DN at the full well (1023 / 6000)
  black_level_dn: 16       # a 10-bit pedestal, removed after quantisation; an estimate
  adc_bits: 10             # OmniVision and similar VGA/HD webcam sensors: 10-bit raw output (datasheets)
  vignetting: 0.4          # cos^4 at the default camera's corner (38.7 deg) is 0.37, a fall-off of 0.63;
                           # webcam lenses' relative illumination at the corner is 50-70 %: 0.4
optics:
  f_number: 2.0            # fixed-aperture webcam lenses: f/2.0-f/2.8 (e.g. Logitech C270's published f/2.0)
  focus_m: 1.0             # a fixed-focus lens set for a desk's distance; an estimate
  pixel_pitch_m: 2.8e-6    # 1/4" HD sensors: 2.8-3.0 um pixels (e.g. the C270's 1280x720 on 1/4")
output:
  bayer: true              # an RGGB colour filter, demosaicked in the camera's ISP
  gamma: 2.2               # sRGB-like output encoding
  jpeg_quality: 75         # MJPEG over UVC; libjpeg's default quality
  downsample: 1
