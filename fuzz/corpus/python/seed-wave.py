# Choregraphe bezier export in Python, written by Chorus from `Wave`.
# Times in seconds, angles in radians; play with ALMotion.angleInterpolationBezier.
from naoqi import ALProxy
names = list()
times = list()
keys = list()

names.append("HeadYaw")
times.append([0.04, 1, 2])
keys.append([[0, [3, -0, -0], [3, 0.32, 0]], [-0.5323254218582705, [3, -0.32, 0], [3, 0.32, 0]], [0.5323254218582705, [3, -0.3333333333333333, -0.3548836145721803], [3, 0, 0]]])

names.append("RShoulderPitch")
times.append([0.04, 1.6, 3])
keys.append([[1.3962634015954636, [3, -0, -0], [3, 0.52, 0]], [-1.0471975511965976, [3, -0.52, -0], [3, 0.4666666666666666, 0]], [1.3962634015954636, [3, -0.4666666666666666, -0], [3, 0, 0]]])

try:
  # uncomment the following line and modify the IP if you use this script outside Choregraphe.
  # motion = ALProxy("ALMotion", IP, 9559)
  motion = ALProxy("ALMotion")
  motion.angleInterpolationBezier(names, times, keys)
except BaseException as err:
  print(err)
