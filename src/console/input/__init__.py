"""Hand controllers for the console: evdev devices (SpaceMouse-class, gamepads) mapped to Cartesian rates."""
