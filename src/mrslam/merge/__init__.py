"""mrslam.merge."""
