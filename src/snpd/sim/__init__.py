"""The digital twin: TurtleBot3 model, leader paths, camera measurement model, the closed loop."""
