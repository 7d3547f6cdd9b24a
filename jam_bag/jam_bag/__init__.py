"""rosbag2-compatible bags (metadata.yaml + MCAP, CDR messages, ros2msg schemas) without rosbag2:
BagWriter writes them, bag_info, bag_schemas, iter_messages and recover read finalized bags and those a
killed recorder left.  No rclpy here (the recorder and player nodes use it).  Errors: BagError."""
from .msgtypes import message_definition, normalize_type, type_hash
from .reader import MessageIterator, bag_info, bag_schemas, iter_messages, messages_recorded, recover
from .writer import DEFAULT_CHUNK_SIZE, DEFAULT_QOS, GAP_TOPIC, GAPS_KEY, BagError, BagWriter

__all__ = ["BagError", "BagWriter", "DEFAULT_CHUNK_SIZE", "DEFAULT_QOS", "GAP_TOPIC", "GAPS_KEY", "MessageIterator", "bag_info",
           "bag_schemas", "iter_messages", "message_definition", "messages_recorded", "normalize_type", "recover", "type_hash"]
