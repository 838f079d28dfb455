"""MAVLink message encoding for the vehicle endpoint: the one place where values meet the wire.

The vehicle (``vehicle_sim.sitl``) describes itself with plain value objects whose field
names carry their units (:class:`VehicleSnapshot`, :class:`NavOutput`); the functions
here turn them into pymavlink (common dialect, MAVLink 2) message objects. Nothing else
in the project builds telemetry messages field by field, so the unit conversions (rad to
cdeg, m to 1e-7 deg, m/s to cm/s, s to ms, thrust to PWM) are all in this module.

Telemetry streams (:data:`STREAMS`): each has a message id, a default rate in Hz of
*simulation* time (at speed-up K the wall-clock rate is K times higher, as in ArduPilot's
SITL) and an encoder that returns the messages of one emission (NAMED_VALUE_FLOAT sends
three named values per emission). ``docs/mavlink.md`` lists them.

Local frame and home: positions are local NED metres from a home point; latitude and
longitude come from :class:`LocalGeo`, a tangent-plane (flat-earth) conversion with the
WGS-84 radii of curvature at home (error below 1 cm at 1 km from home, far below the
1.1 cm resolution of a 1e-7 degree integer).

PROTOCOL_VERSION (id 300) is missing from pymavlink 2.4.50's dialects although the
common dialect's MAV_CMD_REQUEST_PROTOCOL_VERSION asks for it; :class:`ProtocolVersionMessage`
defines it from the MAVLink definition (CRC extra 217, checked against pymavlink's own
generator in the tests) and registers it in the dialect's decoding map so that both ends
decode it.
"""
from __future__ import annotations

import binascii
import inspect
import math
import operator
import struct
from dataclasses import dataclass, field
from typing import Callable, Sequence

from pymavlink.dialects.v20 import common as mavlink

from autopilot.frozen import fast_init

try:        # pymavlink's own dependency (its CRC); binascii below when it is missing
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - pymavlink installed without it
    _mcrf4xx = None

__all__ = [
    "mavlink",
    "NavOutput",
    "VehicleSnapshot",
    "LocalGeo",
    "StreamSpec",
    "STREAMS",
    "STREAM_BY_ID",
    "NAMED_FLOAT_NAMES",
    "NAMED_FORCE_NAMES",
    "NAMED_NEIGHBOUR_NAME",
    "ProtocolVersionMessage",
    "MSG_ID_PROTOCOL_VERSION",
    "statustext_messages",
    "encode_heartbeat",
    "encode_autopilot_version",
    "encode_protocol_version",
    "encode_home_position",
    "thrust_to_pwm",
    "pwm_to_thrust",
    "time_boot_ms",
    "CAPABILITIES",
    "AUTOPILOT",
    "FIRMWARE_VERSION",
    "x25_crc",
    "pack_frame",
    "pack_fields",
]

#: Software version reported in AUTOPILOT_VERSION (major, minor, patch).
FIRMWARE_VERSION = (0, 1, 0)

#: MAV_PROTOCOL_CAPABILITY flags the vehicle reports.
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

#: HEARTBEAT ``autopilot``: ArduPilot's, so that every ground station carries parameter
#: values C-cast (MAVSDK and MAVProxy encode bytewise for any other autopilot) and names
#: the custom modes with ArduSub's table (docs/mavlink.md, "Ground stations").
AUTOPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

#: Names of the NAMED_VALUE_FLOAT stream, in emission order (at most 10 characters).
NAMED_FLOAT_NAMES = ("PATH_TAU", "BETA", "COORD_ERR")
#: Names added when the snapshot has them: the law's commanded generalized force
#: (``tau_n``) and a fleet member's neighbour error (``neighbour_error``).
NAMED_FORCE_NAMES = ("TAU_U", "TAU_V", "TAU_R")
NAMED_NEIGHBOUR_NAME = "NBR_ERR"

_RAD2DEG = 180.0 / math.pi


# --------------------------------------------------------------------------------------
# PROTOCOL_VERSION (id 300), absent from pymavlink 2.4.50
# --------------------------------------------------------------------------------------
MSG_ID_PROTOCOL_VERSION = 300


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION (300): version, min_version, max_version (MAVLink version x 100),
    spec_version_hash and library_version_hash (8 bytes each)."""

    id = MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash",
                  "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int,
                 spec_version_hash: Sequence[int], library_version_hash: Sequence[int]):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra,
                          self.unpacker.pack(self.version, self.min_version, self.max_version,
                                             *self.spec_version_hash,
                                             *self.library_version_hash),
                          force_mavlink1=force_mavlink1)


mavlink.mavlink_map.setdefault(MSG_ID_PROTOCOL_VERSION, ProtocolVersionMessage)


# --------------------------------------------------------------------------------------
# Packing frames without pymavlink's per-frame overhead
# --------------------------------------------------------------------------------------
#: Bit reversal of a byte.
_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def x25_crc(data: bytes, crc: int = 0xFFFF) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, "X.25") of ``data``, from ``crc``.

    MCRF4XX is the bit-reflected form of CRC-16/CCITT (polynomial 0x1021), which
    :func:`binascii.crc_hqx` computes in C: reflecting every input byte, the start value
    and the result turns one into the other. Bitwise the same as pymavlink's ``x25crc``
    (checked in the tests), ten times faster on a frame than its Python loop.
    """
    r = _REV8
    c = binascii.crc_hqx(data.translate(r), (r[crc & 0xFF] << 8) | r[crc >> 8])
    return (r[c & 0xFF] << 8) | r[c >> 8]


#: MAVLink 2 header: magic, payload length, incompat and compat flags, sequence, system,
#: component, message id (24 bits, little-endian: low 16 then high 8).
_HEADER_V2 = struct.Struct("<BBBBBBBHB")


@dataclass(frozen=True, slots=True)
class _FrameSpec:
    msg_id: int
    unpacker: struct.Struct
    crc_extra: bytes
    values: Callable[[object], tuple]


_FRAME_SPECS: dict[type, _FrameSpec | None] = {}


def _frame_spec(cls: type) -> _FrameSpec | None:
    """How to pack a message of class ``cls`` (a class generated by pymavlink for the
    common dialect), or None for any other class (packed by its own ``pack``)."""
    if cls.__module__ != mavlink.__name__ or not hasattr(cls, "unpacker"):
        return None
    kinds = dict(zip(cls.fieldnames, cls.fieldtypes))
    attrs, arrays = [], []
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
        if kinds[name] == "char":          # char arrays: the bytes pymavlink packs
            attrs.append(f"_{name}_raw" if n else name)
        else:
            attrs.append(name)
            if n:
                arrays.append(len(attrs) - 1)
    get = operator.attrgetter(*attrs)
    if len(attrs) == 1:
        values = lambda m: (get(m),)  # noqa: E731
    elif arrays:
        def values(m, get=get, arrays=frozenset(arrays)):
            out = []
            for k, v in enumerate(get(m)):
                if k in arrays:
                    out.extend(v)
                else:
                    out.append(v)
            return out
    else:
        values = get
    return _FrameSpec(cls.id, cls.unpacker, bytes((cls.crc_extra,)), values)


def pack_frame(msg: mavlink.MAVLink_message, seq: int, sysid: int, compid: int) -> bytes:
    """One unsigned MAVLink 2 frame of ``msg``: bitwise what ``msg.pack(mav)`` returns for
    a pymavlink ``MAVLink`` with that ``seq``, ``srcSystem`` and ``srcComponent`` and no
    signing (trailing zero bytes of the payload cut, as MAVLink 2 does), at a fifth of its
    cost (pymavlink builds a header object and a bytearray and runs its CRC in Python).
    Unlike ``msg.pack``, it leaves ``msg`` as it was (no ``get_msgbuf()`` afterwards).
    Messages of classes not generated for the common dialect go through ``msg.pack``."""
    cls = type(msg)
    try:
        spec = _FRAME_SPECS[cls]
    except KeyError:
        spec = _FRAME_SPECS[cls] = _frame_spec(cls)
    if spec is None:
        mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.seq = seq
        return msg.pack(mav)
    return _wrap(spec.unpacker.pack(*spec.values(msg)), spec.msg_id, spec.crc_extra, seq, sysid,
                 compid)


def _wrap(payload: bytes, mid: int, crc_extra: bytes, seq: int, sysid: int, compid: int
          ) -> bytes:
    """The unsigned MAVLink 2 frame of a packed payload (trailing zero bytes cut)."""
    p = payload.rstrip(b"\0") or payload[:1]
    frame = _HEADER_V2.pack(0xFD, len(p), 0, 0, seq, sysid, compid, mid & 0xFFFF, mid >> 16) + p
    crc = _CRC(frame[1:] + crc_extra)
    return frame + crc.to_bytes(2, "little")


#: The frame checksum: :func:`x25_crc`, from fastcrc when it is there (the same values,
#: a quarter of the cost).
_CRC: Callable[[bytes], int] = _mcrf4xx if _mcrf4xx is not None else x25_crc


@dataclass(frozen=True, slots=True)
class _FieldsSpec:
    unpacker: struct.Struct
    order: Callable[[tuple], tuple]
    defaults: tuple
    msg_id: int
    crc_extra: bytes


_FIELDS_SPECS: dict[type, _FieldsSpec | None] = {}


def _fields_spec(cls: type) -> _FieldsSpec | None:
    """How to pack a message of class ``cls`` straight from its constructor's arguments
    (``cls.fieldnames`` order), or None when the constructor does not keep them as the
    wire takes them (numeric arrays) or the class is not the common dialect's."""
    if cls.__module__ != mavlink.__name__ or not hasattr(cls, "unpacker"):
        return None
    kinds = dict(zip(cls.fieldnames, cls.fieldtypes))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    if any(lengths[name] and kinds[name] != "char" for name in cls.fieldnames):
        return None
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    if [p.name for p in params] != list(cls.fieldnames):
        return None
    defaults = tuple(p.default for p in params)
    idx = [cls.fieldnames.index(name) for name in cls.ordered_fieldnames]
    order = operator.itemgetter(*idx) if len(idx) > 1 else (lambda a, i=idx[0]: (a[i],))
    return _FieldsSpec(cls.unpacker, order, defaults, cls.id, bytes((cls.crc_extra,)))


def pack_fields(cls: type, args: tuple, seq: int, sysid: int, compid: int) -> bytes:
    """``pack_frame(cls(*args), seq, sysid, compid)`` without building the message: the
    encoders' ``(class, arguments)`` pairs (:attr:`StreamSpec.fields`) straight to the
    frame (pymavlink's constructors keep their arguments as given, char arrays as the
    raw bytes; arguments left out take the constructor's defaults). Bitwise the same
    bytes (checked in the tests)."""
    try:
        spec = _FIELDS_SPECS[cls]
    except KeyError:
        spec = _FIELDS_SPECS[cls] = _fields_spec(cls)
    if spec is None:
        return pack_frame(cls(*args), seq, sysid, compid)
    if len(args) < len(spec.defaults):
        args = args + spec.defaults[len(args):]
    return _wrap(spec.unpacker.pack(*spec.order(args)), spec.msg_id, spec.crc_extra, seq, sysid,
                 compid)


# --------------------------------------------------------------------------------------
# Value objects
# --------------------------------------------------------------------------------------
@fast_init
@dataclass(frozen=True, slots=True)
class NavOutput:
    """What NAV_CONTROLLER_OUTPUT reports while a path law runs.

    Attributes
    ----------
    xtrack_m : float
        Cross-track error ``ye`` of the running law, m (signed as the law defines it:
        the second coordinate of the vehicle in the target's Serret-Frenet frame).
    nav_bearing_rad : float
        Desired course: the path's tangent heading at the virtual target (rad, NED).
    target_bearing_rad : float
        Bearing from the vehicle to the virtual target (rad, NED).
    wp_dist_m : float
        Distance along the path from the virtual target to the next waypoint, or to the
        end of a finite path (m; 0 when neither exists).
    speed_error_m_s : float
        Surge speed minus its command (m/s).
    """

    xtrack_m: float
    nav_bearing_rad: float
    target_bearing_rad: float
    wp_dist_m: float
    speed_error_m_s: float = 0.0


@fast_init
@dataclass(frozen=True, slots=True)
class VehicleSnapshot:
    """The vehicle at one instant, in SI units, as the telemetry encoders need it.

    Attributes
    ----------
    time_s : float
        Simulation time since start, s (every ``time_boot_ms`` is this).
    unix_time_us : int
        Simulated UNIX time, microseconds (wall clock at start plus ``time_s``).
    custom_mode : int
        Autopilot mode number (``autopilot.loop.Mode`` value).
    mode_flags : int
        MAV_MODE_FLAG bits of the mode (the encoder adds CUSTOM_MODE_ENABLED and, when
        armed, SAFETY_ARMED).
    armed : bool
    system_state : int
        MAV_STATE.
    x_m, y_m, psi_rad : float
        Local NED pose (m, m, rad).
    u_m_s, v_m_s, r_rad_s : float
        Body velocities (m/s, m/s, rad/s).
    vn_m_s, ve_m_s : float
        Velocity over ground in NED, m/s.
    nav : NavOutput or None
        Path-law figures (None outside the path modes: NAV_CONTROLLER_OUTPUT then
        reports zeros).
    path_param, side_slip_rad, coord_error : float
        The NAMED_VALUE_FLOAT values (nan when not defined).
    servo_pwm : tuple of int
        One PWM value (us) per thruster, table order.
    tau_n : tuple of 3 float or None
        The law's commanded generalized force ``(tau_u N, tau_v N, tau_r N m)`` of the
        last period (NAMED_VALUE_FLOAT ``TAU_U``, ``TAU_V``, ``TAU_R``; None: not sent).
    neighbour_error : float or None
        A fleet member's coordination value minus the mean of its fresh neighbours'
        (NAMED_VALUE_FLOAT ``NBR_ERR``; NaN: no fresh neighbour; None: not a member).
    mission_seq, mission_total, mission_state, mission_mode : int
        MISSION_CURRENT fields (MISSION_STATE, and 1 = in mission mode, 2 = suspended).
    sensors_present, sensors_enabled, sensors_health : int
        MAV_SYS_STATUS_SENSOR bitmasks.
    load_permille : int
        Busy share of the main loop over the last second, 0..1000.
    errors_comm : int
        Rejected input (bad frames, MAVLink 1, foreign targets, bad signatures,
        non-finite fields); saturates at 65535 on the wire.
    errors_count : tuple of 4 int
        SYS_STATUS errors_count1..4 (see docs/mavlink.md).
    failsafe_flags : int
        Latched failsafe bits (NAMED_VALUE_INT ``FAILSAFE``).
    paced_steps, late_steps : int
        Control periods run by the paced loop, and those of them that started more than
        one control period after their scheduled wall instant (NAMED_VALUE_INT ``STEPS``,
        ``LATE_STEPS``; both wrap at 2**31).
    """

    time_s: float
    unix_time_us: int
    custom_mode: int
    mode_flags: int
    armed: bool
    system_state: int
    x_m: float
    y_m: float
    psi_rad: float
    u_m_s: float
    v_m_s: float
    r_rad_s: float
    vn_m_s: float
    ve_m_s: float
    nav: NavOutput | None = None
    path_param: float = math.nan
    side_slip_rad: float = math.nan
    coord_error: float = math.nan
    servo_pwm: tuple[int, ...] = ()
    tau_n: tuple[float, float, float] | None = None
    neighbour_error: float | None = None
    mission_seq: int = 0
    mission_total: int = 0
    mission_state: int = 0
    mission_mode: int = 0
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    load_permille: int = 0
    errors_comm: int = 0
    errors_count: tuple[int, int, int, int] = (0, 0, 0, 0)
    failsafe_flags: int = 0
    paced_steps: int = 0
    late_steps: int = 0


# --------------------------------------------------------------------------------------
# Geography
# --------------------------------------------------------------------------------------
_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class LocalGeo:
    """Tangent-plane conversion between local NED metres and latitude/longitude.

    Parameters
    ----------
    lat0_deg, lon0_deg : float
        Home, degrees (latitude in [-90, 90], longitude in [-180, 180]).
    """

    lat0_deg: float = 0.0
    lon0_deg: float = 0.0
    _m_per_rad_lat: float = field(init=False, repr=False)
    _m_per_rad_lon: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name, lim in (("lat0_deg", 90.0), ("lon0_deg", 180.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= lim):
                raise ValueError(f"{name}: expected a finite angle in [-{lim:g}, {lim:g}] deg, "
                                 f"got {v!r}")
        phi = math.radians(self.lat0_deg)
        s2 = math.sin(phi) ** 2
        w = math.sqrt(1.0 - _WGS84_E2 * s2)
        meridian = _WGS84_A * (1.0 - _WGS84_E2) / w ** 3
        prime = _WGS84_A / w
        object.__setattr__(self, "_m_per_rad_lat", meridian)
        object.__setattr__(self, "_m_per_rad_lon", max(prime * math.cos(phi), 1e-3))

    def to_global(self, north_m: float, east_m: float) -> tuple[float, float]:
        """``(lat_deg, lon_deg)`` of a local point."""
        lat = self.lat0_deg + math.degrees(north_m / self._m_per_rad_lat)
        lon = self.lon0_deg + math.degrees(east_m / self._m_per_rad_lon)
        lon = (lon + 180.0) % 360.0 - 180.0
        return lat, lon

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """``(north_m, east_m)`` of a latitude/longitude (nearest longitude branch)."""
        dlon = (lon_deg - self.lon0_deg + 180.0) % 360.0 - 180.0
        return (math.radians(lat_deg - self.lat0_deg) * self._m_per_rad_lat,
                math.radians(dlon) * self._m_per_rad_lon)


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------
def time_boot_ms(time_s: float) -> int:
    """Simulation time as MAVLink's ``time_boot_ms`` (uint32, wraps after 49.7 days), to the
    nearest millisecond: truncation turned float noise (0.58 s stored as 0.57999...) into
    a 1 ms step, so a 20 ms stream showed intervals of 19 and 21 ms."""
    return int(time_s * 1000.0 + 0.5) & 0xFFFFFFFF


#: The largest float32: a finite value beyond it cannot be packed (struct raises).
_FLT_MAX = 3.4028234663852886e38


def _f(x: float) -> float:
    """A float field: non-finite values are sent as 0 (a NaN on the wire helps no GCS),
    finite ones clipped to the float32 range."""
    return max(-_FLT_MAX, min(_FLT_MAX, x)) if math.isfinite(x) else 0.0


def _f32(x: float) -> float:
    """A float field that keeps NaN (NAMED_VALUE_FLOAT): clipped to the float32 range."""
    return max(-_FLT_MAX, min(_FLT_MAX, x)) if math.isfinite(x) else math.nan


def _clamp_int(x: float, lo: int, hi: int) -> int:
    if not math.isfinite(x):
        return 0
    return max(lo, min(hi, int(round(x))))


def _cdeg_0_36000(angle_rad: float) -> int:
    d = math.degrees(angle_rad) % 360.0
    return _clamp_int(d * 100.0, 0, 35999)


def _deg_pm180(angle_rad: float) -> int:
    d = (math.degrees(angle_rad) + 180.0) % 360.0 - 180.0
    return _clamp_int(d, -180, 180)


def thrust_to_pwm(thrust_n: float, lo_n: float, hi_n: float) -> int:
    """PWM (us) of a thruster: 1500 at zero thrust, 1900 at the forward limit ``hi_n``
    (> 0), 1100 at the reverse limit ``lo_n`` (< 0), linear in between."""
    if thrust_n >= 0.0:
        frac = thrust_n / hi_n if hi_n > 0.0 else 0.0
    else:
        frac = -thrust_n / lo_n if lo_n < 0.0 else 0.0
    return _clamp_int(1500.0 + 400.0 * max(-1.0, min(1.0, frac)), 1100, 1900)


def pwm_to_thrust(pwm_us: float, lo_n: float, hi_n: float) -> float:
    """Thrust (N) of a thruster's PWM (us): the inverse of :func:`thrust_to_pwm` (its
    resolution: 1/400 of each side's range), ``hi_n`` (> 0) at 1900, ``lo_n`` (< 0) at
    1100, 0 at 1500."""
    frac = (pwm_us - 1500) / 400.0
    return frac * hi_n if frac >= 0 else -frac * lo_n


# --------------------------------------------------------------------------------------
# Encoders
# --------------------------------------------------------------------------------------
def _heartbeat(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    base = s.mode_flags | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if s.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return [(mavlink.MAVLink_heartbeat_message,
             (mavlink.MAV_TYPE_SUBMARINE, AUTOPILOT, base & 0xFF,
              s.custom_mode & 0xFFFFFFFF, s.system_state, 3))]


def encode_heartbeat(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    """The HEARTBEAT of ``s`` (a list of one message)."""
    return [cls(*args) for cls, args in _heartbeat(s, geo)]


def _sys_status(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    e = [min(max(int(v), 0), 65535) for v in s.errors_count]
    return [(mavlink.MAVLink_sys_status_message,
             (s.sensors_present, s.sensors_enabled, s.sensors_health,
              min(max(int(s.load_permille), 0), 1000), 65535, -1, -1, 0,
              min(max(int(s.errors_comm), 0), 65535), e[0], e[1], e[2], e[3]))]


def _system_time(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    return [(mavlink.MAVLink_system_time_message,
             (int(s.unix_time_us), time_boot_ms(s.time_s)))]


def _attitude(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    psi = (s.psi_rad + math.pi) % (2.0 * math.pi) - math.pi
    return [(mavlink.MAVLink_attitude_message,
             (time_boot_ms(s.time_s), 0.0, 0.0, _f(psi), 0.0, 0.0, _f(s.r_rad_s)))]


def _local_position(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    return [(mavlink.MAVLink_local_position_ned_message,
             (time_boot_ms(s.time_s), _f(s.x_m), _f(s.y_m), 0.0, _f(s.vn_m_s), _f(s.ve_m_s),
              0.0))]


def _global_position(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    geo = geo or LocalGeo()
    lat, lon = geo.to_global(_f(s.x_m), _f(s.y_m))
    return [(mavlink.MAVLink_global_position_int_message,
             (time_boot_ms(s.time_s), _clamp_int(lat * 1e7, -900000000, 900000000),
              _clamp_int(lon * 1e7, -1800000000, 1800000000), 0, 0,
              _clamp_int(s.vn_m_s * 100.0, -32768, 32767),
              _clamp_int(s.ve_m_s * 100.0, -32768, 32767), 0, _cdeg_0_36000(s.psi_rad)))]


def _nav_controller(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    n = s.nav
    if n is None:
        return [(mavlink.MAVLink_nav_controller_output_message,
                 (0.0, 0.0, 0, 0, 0, 0.0, 0.0, 0.0))]
    return [(mavlink.MAVLink_nav_controller_output_message,
             (0.0, 0.0, _deg_pm180(n.nav_bearing_rad), _deg_pm180(n.target_bearing_rad),
              _clamp_int(n.wp_dist_m, 0, 65535), 0.0, _f(n.speed_error_m_s), _f(n.xtrack_m)))]


def _servo_output(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    ch = list(s.servo_pwm[:16]) + [0] * (16 - min(16, len(s.servo_pwm)))
    usec = int(s.time_s * 1e6) & 0xFFFFFFFF
    return [(mavlink.MAVLink_servo_output_raw_message, (usec, 0, *ch))]


def _mission_current(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    return [(mavlink.MAVLink_mission_current_message,
             (min(max(s.mission_seq, 0), 65535), min(max(s.mission_total, 0), 65535),
              s.mission_state, s.mission_mode))]


def _extended_sys_state(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    # no VTOL, and "landed" has no meaning for an underwater vehicle: both UNDEFINED
    return [(mavlink.MAVLink_extended_sys_state_message,
             (mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_UNDEFINED))]


_NVF = mavlink.MAVLink_named_value_float_message
_FLOAT_NAMES_B = tuple(n.encode() for n in NAMED_FLOAT_NAMES)
_FORCE_NAMES_B = tuple(n.encode() for n in NAMED_FORCE_NAMES)
_NEIGHBOUR_NAME_B = NAMED_NEIGHBOUR_NAME.encode()


def _named_floats(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    t = time_boot_ms(s.time_s)
    names, vals = _FLOAT_NAMES_B, (s.path_param, s.side_slip_rad, s.coord_error)
    if s.tau_n is not None:
        names, vals = names + _FORCE_NAMES_B, vals + tuple(s.tau_n)
    if s.neighbour_error is not None:
        names, vals = names + (_NEIGHBOUR_NAME_B,), vals + (s.neighbour_error,)
    return [(_NVF, (t, name, _f32(v))) for name, v in zip(names, vals)]


def _named_ints(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    t = time_boot_ms(s.time_s)
    cls = mavlink.MAVLink_named_value_int_message
    return [(cls, (t, b"FAILSAFE", int(s.failsafe_flags))),
            (cls, (t, b"STEPS", int(s.paced_steps) % 2**31)),
            (cls, (t, b"LATE_STEPS", int(s.late_steps) % 2**31))]


def _vfr_hud(s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
    gs = _f(math.hypot(_f(s.vn_m_s), _f(s.ve_m_s)))
    heading = _cdeg_0_36000(s.psi_rad) // 100
    return [(mavlink.MAVLink_vfr_hud_message,
             (_f(math.hypot(s.u_m_s, s.v_m_s)), gs, heading, 0, 0.0, 0.0))]


def encode_autopilot_version(sysid: int) -> mavlink.MAVLink_autopilot_version_message:
    major, minor, patch = FIRMWARE_VERSION
    sw = (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, int(sysid), [0] * 18)


def encode_protocol_version() -> ProtocolVersionMessage:
    return ProtocolVersionMessage(200, 200, 200, [0] * 8, [0] * 8)


def encode_home_position(geo: LocalGeo, time_s: float) -> mavlink.MAVLink_home_position_message:
    return mavlink.MAVLink_home_position_message(
        _clamp_int(geo.lat0_deg * 1e7, -900000000, 900000000),
        _clamp_int(geo.lon0_deg * 1e7, -1800000000, 1800000000), 0, 0.0, 0.0, 0.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(time_s * 1e6))


def statustext_messages(severity: int, text: str, chunk_id: int) -> list:
    """STATUSTEXT messages for ``text``: one when it fits 50 characters, otherwise
    chunks of 50 sharing ``id = chunk_id`` (1..65535) with ``chunk_seq`` 0, 1, ...
    (MAVLink 2 extension). The last chunk is shorter than 50 characters: a text whose
    length is a multiple of 50 gets a final empty chunk."""
    raw = text.encode("utf-8", "replace")
    if len(raw) <= 50:
        return [mavlink.MAVLink_statustext_message(severity, raw, 0, 0)]
    out = []
    for i in range(0, len(raw), 50):
        out.append(mavlink.MAVLink_statustext_message(severity, raw[i:i + 50], chunk_id,
                                                      i // 50))
    if len(raw) % 50 == 0:
        out.append(mavlink.MAVLink_statustext_message(severity, b"", chunk_id, len(out)))
    return out


# --------------------------------------------------------------------------------------
# Stream registry
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StreamSpec:
    """One telemetry stream: message id, name, default rate (Hz of simulation time) and
    its encoder ``fields(snapshot, geo) -> list of (message class, constructor
    arguments)``: :meth:`encode` builds the messages, :func:`pack_fields` their frames
    without building them (the vehicle's telemetry path)."""

    msg_id: int
    name: str
    default_hz: float
    fields: Callable[[VehicleSnapshot, LocalGeo | None], list]

    def encode(self, s: VehicleSnapshot, geo: LocalGeo | None = None) -> list:
        """The messages of one emission."""
        return [cls(*args) for cls, args in self.fields(s, geo)]


STREAMS: tuple[StreamSpec, ...] = (
    StreamSpec(mavlink.MAVLINK_MSG_ID_HEARTBEAT, "HEARTBEAT", 1.0, _heartbeat),
    StreamSpec(mavlink.MAVLINK_MSG_ID_SYS_STATUS, "SYS_STATUS", 1.0, _sys_status),
    StreamSpec(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, "SYSTEM_TIME", 1.0, _system_time),
    StreamSpec(mavlink.MAVLINK_MSG_ID_ATTITUDE, "ATTITUDE", 10.0, _attitude),
    StreamSpec(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, "LOCAL_POSITION_NED", 10.0,
               _local_position),
    StreamSpec(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "GLOBAL_POSITION_INT", 5.0,
               _global_position),
    StreamSpec(mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, "NAV_CONTROLLER_OUTPUT", 5.0,
               _nav_controller),
    StreamSpec(mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, "SERVO_OUTPUT_RAW", 5.0, _servo_output),
    StreamSpec(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, "MISSION_CURRENT", 1.0, _mission_current),
    StreamSpec(mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, "NAMED_VALUE_FLOAT", 5.0, _named_floats),
    StreamSpec(mavlink.MAVLINK_MSG_ID_NAMED_VALUE_INT, "NAMED_VALUE_INT", 1.0, _named_ints),
    StreamSpec(mavlink.MAVLINK_MSG_ID_VFR_HUD, "VFR_HUD", 2.0, _vfr_hud),
    # off by default; REQUEST_MESSAGE and SET_MESSAGE_INTERVAL serve it (MAVSDK asks)
    StreamSpec(mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE", 0.0,
               _extended_sys_state),
)

STREAM_BY_ID: dict[int, StreamSpec] = {s.msg_id: s for s in STREAMS}
