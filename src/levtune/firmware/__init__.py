"""What the MCU runs: reference plans (float32, fixed point), C headers, vendor forms."""
