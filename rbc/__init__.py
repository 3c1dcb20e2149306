"""Rigid-body core: URDF model, contact, simulation."""

from rbc.contact import ContactForce, PlaneContact
from rbc.exceptions import RbcError
from rbc.model import DynamicsTerms, RobotModel, sdc_from_terms

__all__ = [
    "ContactForce",
    "DynamicsTerms",
    "PlaneContact",
    "RbcError",
    "RobotModel",
    "sdc_from_terms",
]
