#!/usr/bin/python3
"""Writes corpus.txt, the training text of the tiny SentencePiece model (see README.md).

Robot-manipulation instructions in the styles of LIBERO, CALVIN and the embedded SO-101
pick-place benchmark, and pi0.5 prompt lines ("Task: ..., State: ...;" / "Action: ") with
discretised state bins, from a fixed seed.
"""
import random
import sys

COLOURS = ["red", "green", "blue", "yellow", "pink", "black", "white", "orange", "purple"]
OBJECTS = ["block", "cube", "bowl", "plate", "mug", "cup", "bottle", "ketchup", "butter", "cream cheese",
           "alphabet soup", "tomato sauce", "milk", "orange juice", "basket", "book", "box", "can"]
PLACES = ["plate", "bin", "basket", "tray", "drawer", "stove", "cabinet", "table", "shelf", "box",
          "wooden tray", "caddy", "microwave", "sliding door", "left side", "right side"]
VERBS = ["pick up", "put", "place", "move", "push", "lift", "grasp", "stack", "rotate", "slide", "open",
         "close", "turn on", "turn off"]
FIXED = [
    "open the top drawer of the cabinet", "close the microwave", "turn on the stove",
    "put the wine bottle on top of the cabinet", "push the plate to the front of the stove",
    "push the sliding door to the left", "push the sliding door to the right",
    "turn on the light bulb", "turn off the led", "rotate the red block to the right",
    "lift the blue block from the table", "store the grasped block in the drawer",
    "pick up the black bowl between the plate and the ramekin and place it on the plate",
    "put both the alphabet soup and the tomato sauce in the basket",
    "pick_up_the_red_block_and_place_it_in_the_bin",
]


def sentence(rng):
    verb = rng.choice(VERBS)
    obj = f"{rng.choice(COLOURS)} {rng.choice(OBJECTS)}" if rng.random() < 0.7 else rng.choice(OBJECTS)
    place = rng.choice(PLACES)
    forms = [f"{verb} the {obj}", f"{verb} the {obj} on the {place}", f"{verb} the {obj} in the {place}",
             f"{verb} the {obj} and place it in the {place}", f"{verb} the {obj} to the {place}"]
    return rng.choice(forms)


def prompt(rng, task):
    dims = rng.choice([6, 7, 8, 14, 32])
    bins = [str(min(255, max(-1, int(rng.gauss(128, 70))))) for _ in range(dims)]
    return f"Task: {task}, State: {' '.join(bins)};", "Action: "


def main():
    rng = random.Random(7)
    lines = list(FIXED)
    for _ in range(1500):
        lines.append(sentence(rng))
    for _ in range(600):
        task = rng.choice(FIXED) if rng.random() < 0.3 else sentence(rng)
        lines.extend(prompt(rng, task))
    out = sys.argv[1] if len(sys.argv) > 1 else "corpus.txt"
    with open(out, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
