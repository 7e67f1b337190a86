"""Accelerometer / gyroscope calibration: the Frosio fit (fit), static segments (static),
poses in plain words (poses), the verdict (assess), recordings (source, offline), the
interactive wizard (wizard, console) and its shared ending (conclude), and a simulated
board with known errors (simulate)."""
