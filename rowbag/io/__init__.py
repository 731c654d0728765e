"""Reading field logs (MCAP, ROS 2 bags, ROS 1 bags), decoding messages, topic roles, transforms,
and writing MCAP."""

from rowbag.io.reader import Bag, BagMessage, TopicInfo, open_bag

__all__ = ["Bag", "BagMessage", "TopicInfo", "open_bag"]
