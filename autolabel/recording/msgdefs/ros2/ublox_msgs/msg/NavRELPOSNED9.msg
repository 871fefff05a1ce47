# NAV-RELPOSNED (0x01 0x3C), u-blox 9: the vector from the reference (moving base) antenna
# to the rover antenna, in the NED frame at the reference station (ublox_msgs, ROS 2).

uint8 CLASS_ID = 1
uint8 MESSAGE_ID = 60

uint8 version
uint8 reserved1
uint16 ref_station_id
uint32 i_tow             # GPS time of week [ms]

int32 rel_pos_n          # [cm]
int32 rel_pos_e          # [cm]
int32 rel_pos_d          # [cm]
int32 rel_pos_length     # [cm]
int32 rel_pos_heading    # [1e-5 deg], clockwise from north
uint8[4] reserved2
int8 rel_pos_hpn         # [0.1 mm]
int8 rel_pos_hpe         # [0.1 mm]
int8 rel_pos_hpd         # [0.1 mm]
int8 rel_pos_hp_length   # [0.1 mm]

uint32 acc_n             # [0.1 mm]
uint32 acc_e             # [0.1 mm]
uint32 acc_d             # [0.1 mm]
uint32 acc_length        # [0.1 mm]
uint32 acc_heading       # [1e-5 deg]

uint8[4] reserved3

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
