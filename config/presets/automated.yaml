# Automated lane tracking ("hands-free", study I): full authority, same shape.
guidance:
  gains: {k1: 1.0, a1: 1.9, a2: 0.05, a3: 38.0, a4: 1.9}
