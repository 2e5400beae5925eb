# Intensity samples of a sonar image, little-endian unless is_bigendian.
bool is_bigendian

uint32 DTYPE_UINT8 = 0
uint32 DTYPE_INT8 = 1
uint32 DTYPE_UINT16 = 2
uint32 DTYPE_INT16 = 3
uint32 DTYPE_UINT32 = 4
uint32 DTYPE_INT32 = 5
uint32 DTYPE_UINT64 = 6
uint32 DTYPE_INT64 = 7
uint32 DTYPE_FLOAT32 = 8
uint32 DTYPE_FLOAT64 = 9

uint32 dtype

# number of beams in the image
uint32 beam_count

# samples, one row of beam_count samples per range bin
uint8[] data
