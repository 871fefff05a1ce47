# A more complete GPS fix to supplement sensor_msgs/NavSatFix (gps_common, ROS 1).
Header header

GPSStatus status

# Latitude, longitude (degrees), altitude (m)
float64 latitude
float64 longitude
float64 altitude

# Direction (degrees from north)
float64 track

# Ground speed (meters/second)
float64 speed

# Vertical speed (meters/second)
float64 climb

# Device orientation (units in degrees)
float64 pitch
float64 roll
float64 dip

# GPS time
float64 time

# Dilution of precision; Xdop<=0 means the value is unknown
float64 gdop
float64 pdop
float64 hdop
float64 vdop
float64 tdop

# Uncertainty of measurement, 95% confidence
float64 err
float64 err_horz
float64 err_vert
float64 err_track
float64 err_speed
float64 err_climb
float64 err_time
float64 err_pitch
float64 err_roll
float64 err_dip

# Position covariance [m^2], East, North, Up, row-major
float64[9] position_covariance

uint8 COVARIANCE_TYPE_UNKNOWN = 0
uint8 COVARIANCE_TYPE_APPROXIMATED = 1
uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN = 2
uint8 COVARIANCE_TYPE_KNOWN = 3

uint8 position_covariance_type
