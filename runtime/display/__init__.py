"""What draws: `pantomap view` and `pantomap render`, and the clips (bodies and faces) they show."""
