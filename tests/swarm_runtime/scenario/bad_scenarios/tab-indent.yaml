sensors:
	camera: {}
