"""mrslam.team."""
