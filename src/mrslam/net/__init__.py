"""mrslam.net."""
