# Time since the UNIX epoch: whole seconds plus nanoseconds (0 .. 999999999).
int32 sec
uint32 nanosec
