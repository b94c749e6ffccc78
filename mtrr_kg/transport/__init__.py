"""The bus to vehicles and operator: one small interface, an in-process bus and MQTT."""

from mtrr_kg.transport.base import AckToken, Handler, Subscription, Transport, topic_matches
from mtrr_kg.transport.inprocess import InProcessBus

__all__ = ["AckToken", "Handler", "InProcessBus", "Subscription", "Transport", "topic_matches"]
