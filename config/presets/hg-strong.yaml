# Haptic guidance, strong authority (study I).
guidance:
  gains: {k1: 0.5, a1: 1.9, a2: 0.05, a3: 38.0, a4: 1.9}
