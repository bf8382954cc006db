"""mrslam.io."""
