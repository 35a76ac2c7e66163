"""Digital twin from a phone video: frames, pycolmap SfM, gravity and metric scale, obstacles, a scene folder."""
