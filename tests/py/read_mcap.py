"""Reads MCAP files with the `mcap` Python package (the reader behind most
Python tooling): every message through `iter_messages`, counted per topic
and checked against the summary's statistics.

    python3 read_mcap.py FILE.mcap...

Prints one JSON line per file and exits 1 if any file has a problem.
"""

import json
import sys

from mcap.reader import make_reader


def read(path):
    problems = []
    topics = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                t = topics.setdefault(channel.topic, {"count": 0, "last_log_time": 0})
                t["count"] += 1
                t["last_log_time"] = message.log_time
            if summary is None or summary.statistics is None:
                problems.append("no statistics in the summary")
            else:
                total = sum(t["count"] for t in topics.values())
                if summary.statistics.message_count != total:
                    problems.append(
                        f"summary says {summary.statistics.message_count} messages, read {total}"
                    )
                for cid, count in summary.statistics.channel_message_counts.items():
                    topic = summary.channels[cid].topic
                    got = topics.get(topic, {}).get("count", 0)
                    if got != count:
                        problems.append(f"{topic}: summary says {count}, read {got}")
    except Exception as e:  # noqa: BLE001 - any reader failure is the finding
        problems.append(f"cannot read: {e}")
    return {"file": path, "topics": topics, "problems": problems}


def main():
    failed = False
    for path in sys.argv[1:]:
        result = read(path)
        failed = failed or bool(result["problems"])
        print(json.dumps(result))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
