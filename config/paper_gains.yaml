# The published gains, ordered [kp1, ki1, kd1, kp2, ki2, kd2].
ga: [99.4610, 0.1287, 4.5571, 191.7988, 1.3629, 8.9214]    # Table 3
abc: [100.0007, 0.0, 4.5167, 200.0, 0.0, 9.0333]           # Table 5
