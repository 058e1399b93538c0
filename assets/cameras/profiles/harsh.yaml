# A harsh camera: a cheap VGA webcam sensor (OmniVision OV7725 class, 6 um pixels) in dim light (100 lux),
# long exposures, a slow rolling shutter, strong JPEG, a lens focused far away, lighting that changes.
name: harsh
exposure:
  time_s: 0.030
  auto:
    target: 0.5
    delay_frames: 4        # a slow AE loop; an estimate
    rate: 0.4
    min_s: 1.0e-4
    max_s: 0.033
shutter:
  line_delay_s: 60.0e-6    # issue 27's harshest line delay; the OV7725 at 30 fps reads 510 lines in 33 ms: 65 us
motion:
  subframe_px: 0.5
  max_subframes: 48
lighting:
  change: 0.4              # +-40 % light over the change period (clouds, a door opening); an estimate
  change_period_s: 6.0
  ambient: 0.15            # a dim room: less fill light than the renderer's 0.35
  lights:                  # a ceiling lamp 2 m up, 1.5 m ahead and to the left: one side of the prism lit
    - {kind: point, position: [1.5, 1.0, 2.0], intensity: 6.0}
  face_roughness: 0.35     # laminated faces: a specular lobe (glare) toward the lamp's mirror direction
sensor:
  # derived: 100 lux on white paper (0.8): 25 cd/m^2; at f/1.8 (0.9): pi * 25 * 0.9 / (4 * 3.24) = 5.5 lux;
  # a 6 um pixel (36e-12 m^2): 5.5 * 4.1e15 * 36e-12 = 8.1e5 photons/s; QE times the colour filter 0.3
  white_e_per_s: 2.4e+5
  full_well_e: 4000        # an estimate for an old 6 um 3T pixel with a small conversion capacitance
  read_noise_e: 20.0       # issue 27's harshest read noise
  gain_dn_per_e: 0.256     # derived: 10-bit (1023 DN) at the full well
  black_level_dn: 16
  adc_bits: 10             # OV7725 datasheet: 10-bit raw RGB
  vignetting: 0.5          # a cheap wide lens; an estimate
optics:
  f_number: 1.8
  focus_m: 2.0             # focused beyond the robots
  pixel_pitch_m: 6.0e-6    # OV7725 datasheet: 6 um x 6 um pixels
output:
  bayer: true
  gamma: 2.2
  jpeg_quality: 30         # issue 27's harshest JPEG quality
  downsample: 1
