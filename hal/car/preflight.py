"""Checks `deepnncar up --hal car` runs before it starts any actor, so that pigpiod down or no camera is one line and
exit status 2, not actors that exit one after another (docs/car-setup.md, "When something is wrong")."""

from __future__ import annotations

from deepnncar.hal.car.factory import open_camera
from deepnncar.hal.car.params import CarHalParams
from deepnncar.hal.car.pigpio_link import probe_pigpiod


def check_pigpiod(params: CarHalParams) -> None:
    """pigpiod accepts connections (the GPIO and opto-coupler actors need it); UserError naming it otherwise.
    A socket connect only, so it is quick and needs no OpenCV."""
    probe_pigpiod(params.pigpio_host, params.pigpio_port)


def check_camera(params: CarHalParams) -> None:
    """The camera source opens; it is released again at once, as the camera actor will open it."""
    open_camera(params).release()
