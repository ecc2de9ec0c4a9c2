"""The closed loop: the plant side and the firmware side of the frames, and the loop that joins them."""
