"""dora echo node: send back every ping as pong."""

from dora import Node

node = Node()
for event in node:
    if event["type"] == "INPUT" and event["id"] == "ping":
        node.send_output("pong", event["value"], event["metadata"])
    elif event["type"] == "STOP":
        break
