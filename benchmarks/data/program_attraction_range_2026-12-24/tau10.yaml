attraction_thresholds: [0.01, 0.005, 0.002, 0.001]
