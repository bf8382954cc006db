"""mrslam.planning."""
