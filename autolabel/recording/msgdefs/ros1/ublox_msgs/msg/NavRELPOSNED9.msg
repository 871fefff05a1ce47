# NAV-RELPOSNED (0x01 0x3C), u-blox 9: the vector from the reference (moving base) antenna
# to the rover antenna, in the NED frame at the reference station (ublox_msgs, ROS 1).

uint8 CLASS_ID = 1
uint8 MESSAGE_ID = 60

uint8 version
uint8 reserved0
uint16 refStationId
uint32 iTOW             # GPS time of week [ms]

int32 relPosN           # [cm]
int32 relPosE           # [cm]
int32 relPosD           # [cm]
int32 relPosLength      # [cm]
int32 relPosHeading     # [1e-5 deg], clockwise from north
uint8[4] reserved1
int8 relPosHPN          # [0.1 mm]
int8 relPosHPE          # [0.1 mm]
int8 relPosHPD          # [0.1 mm]
int8 relPosHPLength     # [0.1 mm]

uint32 accN             # [0.1 mm]
uint32 accE             # [0.1 mm]
uint32 accD             # [0.1 mm]
uint32 accLength        # [0.1 mm]
uint32 accHeading       # [1e-5 deg]

uint8[4] reserved2

uint32 flags
uint32 FLAGS_GNSS_FIX_OK = 1
uint32 FLAGS_DIFF_SOLN = 2
uint32 FLAGS_REL_POS_VALID = 4
uint32 FLAGS_CARR_SOLN_MASK = 24
uint32 FLAGS_CARR_SOLN_NONE = 0
uint32 FLAGS_CARR_SOLN_FLOAT = 8
uint32 FLAGS_CARR_SOLN_FIXED = 16
uint32 FLAGS_IS_MOVING = 32
uint32 FLAGS_REF_POS_MISS = 64
uint32 FLAGS_REF_OBS_MISS = 128
uint32 FLAGS_REL_POS_HEAD_VALID = 256
uint32 FLAGS_REL_POS_NORM = 512
