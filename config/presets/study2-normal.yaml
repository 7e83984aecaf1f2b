# Study II gains (sec. 3.2.2.3), normal authority.
guidance:
  gains: {k1: 0.25, a1: 3.2, a2: 0.08, a3: 20.0, a4: 0.50}
