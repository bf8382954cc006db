"""mrslam.align."""
