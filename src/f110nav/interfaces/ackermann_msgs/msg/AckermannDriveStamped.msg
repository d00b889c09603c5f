# Time stamped drive command for robots with Ackermann steering (F1TENTH topic /drive).
std_msgs/Header header
AckermannDrive drive
