# Simulator settings of the sample corpus (overlaid on rowbag's defaults; see `rowbag config`).
sim:
  row_length: 16.0        # m, like the Riseholme rows; every run drives the whole row
  speed: 0.5              # m/s scripted cruise speed (thesis 6.4 real runs: v_max 0.4-0.5)
  lidar_azimuth_res: 2.0  # deg; VLP-16 at 5 Hz is 0.1 deg natively: 1 in 20 columns kept (size budget)
