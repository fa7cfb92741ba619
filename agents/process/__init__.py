"""An AUV as an operating-system process: start-up and the thin Zenoh node that hosts a core."""
