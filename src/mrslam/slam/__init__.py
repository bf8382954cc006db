"""mrslam.slam."""
