"""A camera source off the simulator: an OpenCV `VideoCapture` (a device, a video file, a stream URL)
publishing RGB frames (`source.py` the library, `stage.py` the stage), and a preview that counts them."""
