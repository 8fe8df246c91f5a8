"""The world: launches, the thrower's hand motion, the camera (noise)."""
