"""Pure math: the seed's formulas, filters, face geometry, expressions and profiles,
calibration, ARKit names. Imports only core, numpy and OpenCV."""
