"""Published numbers the tests check against, transcribed once from SPEC.md by hand (independent
of the package's own copies)."""

# Table 4 of the publication (SPEC section 8), values only, copied literally: the independent
# reference for the regression predictions (brake_env.risk holds its own copy).
TABLE_4 = {
    "F_RF": {"a0": 1.741e3, "b1": 3.184e0, "b2": -1.962e4, "b3": 7.539e0, "c12": 5.903e0,
             "c13": 4.668e-2, "c23": 2.327e1, "c11": -1.022e-3, "c22": 3.867e4,
             "c33": 2.328e-1},
    "F_CF": {"a0": -1.257e4, "b1": 1.286e1, "b2": -3.617e4, "b3": -3.120e2, "c12": 1.509e1,
             "c13": 1.750e-1, "c23": -5.547e2, "c11": 9.970e-4, "c22": -8.603e4,
             "c33": -1.494e0},
    "F_AJ": {"a0": -1.195e4, "b1": 1.564e1, "b2": -1.526e3, "b3": -2.421e2, "c12": -8.310e0,
             "c13": 1.226e-1, "c23": -5.119e2, "c11": -1.337e-3, "c22": -1.423e5,
             "c33": -1.186e0},
}
