"""Frame-to-reference registration: features, matching, homographies and trackers."""
