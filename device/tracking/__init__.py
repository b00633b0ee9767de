"""From frames to landmarks and weights: detectors, landmark backends, the tracker, the
pipeline, video sources."""
