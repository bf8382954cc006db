"""mrslam.viz."""
