"""mrslam.experiments."""
