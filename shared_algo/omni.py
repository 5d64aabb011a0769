# Kinematics of a three-omniwheel robot, wheels 120 degrees apart.
# Frames: world (x, y on the floor, z up; heading CCW from +x) and body (x forward, y left).
# Wheel k sits at angle a_k = offset + k * 2*pi/3 in the body frame, at base_radius R from the
# centre; it rolls along the tangent (-sin a_k, cos a_k) and slides freely along its axle
# (cos a_k, sin a_k). Positive wheel speed turns the robot counter-clockwise.
#
# Inverse:  w_k = (-sin(a_k) vx + cos(a_k) vy + R wz) / r
# Forward (exact inverse: for 120-degree spacing sum sin = sum cos = sum sin*cos = 0 and
#          sum sin^2 = sum cos^2 = 3/2, so M^T M is diagonal):
#   vx = (2r/3) * sum(-sin(a_k) w_k)
#   vy = (2r/3) * sum( cos(a_k) w_k)
#   wz = (r/(3R)) * sum(w_k)

import math

# Lab robot geometry. These are assumptions of ours, not values from the paper.
WHEEL_RADIUS = 0.029     # [m]
BASE_RADIUS = 0.08       # [m] robot centre to wheel contact
MAX_WHEEL_SPEED = 12.0   # [rad/s]
WHEEL_OFFSET = 0.0       # [rad] wheel 0 on the body +x axis; wheels numbered CCW


def world_to_body(vx, vy, heading):
    """World-frame vector -> body frame of a robot with this heading [rad]."""
    c = math.cos(heading)
    s = math.sin(heading)
    return c * vx + s * vy, c * vy - s * vx


def body_to_world(bx, by, heading):
    """Body-frame vector -> world frame of a robot with this heading [rad]."""
    c = math.cos(heading)
    s = math.sin(heading)
    return c * bx - s * by, s * bx + c * by


def limit(w, max_speed):
    """Scale the 3 wheel speeds w (list, in place) by one factor so none exceeds max_speed
    [rad/s]; the body twist keeps its direction. Returns the factor (1.0 when within)."""
    m = abs(w[0])
    if abs(w[1]) > m:
        m = abs(w[1])
    if abs(w[2]) > m:
        m = abs(w[2])
    if m <= max_speed:
        return 1.0
    s = max_speed / m
    w[0] *= s
    w[1] *= s
    w[2] *= s
    return s


class Omni:
    """One robot's wheel geometry, with sin/cos of the wheel angles precomputed.

    wheel_radius     r [m]
    base_radius      R [m], centre to wheel
    max_wheel_speed  [rad/s]
    offset           angle of wheel 0 in the body frame [rad]
    """

    def __init__(self, wheel_radius=WHEEL_RADIUS, base_radius=BASE_RADIUS,
                 max_wheel_speed=MAX_WHEEL_SPEED, offset=WHEEL_OFFSET):
        if wheel_radius <= 0.0 or base_radius <= 0.0 or max_wheel_speed <= 0.0:
            raise ValueError("wheel_radius, base_radius and max_wheel_speed must be > 0")
        self.r = wheel_radius
        self.R = base_radius
        self.max_wheel_speed = max_wheel_speed
        self.offset = offset
        self.sin = [math.sin(offset + k * 2.0 * math.pi / 3.0) for k in range(3)]
        self.cos = [math.cos(offset + k * 2.0 * math.pi / 3.0) for k in range(3)]

    def inverse(self, vx, vy, wz, out):
        """Body twist (vx, vy [m/s], wz [rad/s]) -> wheel speeds [rad/s] written into out
        (a 3-element list); returns out. Not limited: see drive()."""
        r = self.r
        Rw = self.R * wz
        s = self.sin
        c = self.cos
        out[0] = (c[0] * vy - s[0] * vx + Rw) / r
        out[1] = (c[1] * vy - s[1] * vx + Rw) / r
        out[2] = (c[2] * vy - s[2] * vx + Rw) / r
        return out

    def forward(self, w):
        """Wheel speeds w [rad/s] (3) -> body twist (vx, vy [m/s], wz [rad/s])."""
        s = self.sin
        c = self.cos
        k = 2.0 * self.r / 3.0
        vx = -k * (s[0] * w[0] + s[1] * w[1] + s[2] * w[2])
        vy = k * (c[0] * w[0] + c[1] * w[1] + c[2] * w[2])
        wz = self.r * (w[0] + w[1] + w[2]) / (3.0 * self.R)
        return vx, vy, wz

    def limit(self, w):
        """Scale w in place to this robot's max wheel speed; returns the factor."""
        return limit(w, self.max_wheel_speed)

    def drive(self, vx, vy, wz, heading, out):
        """World-frame velocity (vx, vy [m/s]), yaw rate wz [rad/s] and own heading [rad]
        -> limited wheel speeds in out. Returns the limiting factor (1.0 when not limited)."""
        c = math.cos(heading)
        s = math.sin(heading)
        self.inverse(c * vx + s * vy, c * vy - s * vx, wz, out)
        return limit(out, self.max_wheel_speed)
