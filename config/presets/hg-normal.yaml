# Haptic guidance, normal authority (study I; a'2 from Table 4.5).
guidance:
  gains: {k1: 0.25, a1: 1.9, a2: 0.05, a3: 38.0, a4: 1.9}
