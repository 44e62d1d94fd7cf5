"""Screen-space effects, one module per effect: blur, bilateral, ssao, sdf."""
