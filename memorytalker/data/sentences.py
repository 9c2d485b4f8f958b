"""Forty English sentences written for this project (not TIMIT, not the Harvard lists).

They are short (about two to three seconds of speech) and phonetically varied: many
bilabials (p, b, m) that seal the lips, rounded vowels (oo, oh, aw) that funnel and pucker
them, open vowels (ah, a) that drop the jaw, spread vowels (ee, i) and labiodental and other
fricatives (f, v, th, s, sh). Sentence numbers are 1-based, as in VOCASET: sentences 1-40 are
spoken by training speakers, 21-40 by validation and test speakers.
"""

from __future__ import annotations

from memorytalker.errors import MemoryTalkerError

SENTENCES: tuple[str, ...] = (
    "Bob bought a big blue balloon for his mother.",                  # 1
    "Please pass me the warm apple pie.",                             # 2
    "Five vivid violets bloom by the pool in May.",                   # 3
    "Mom moved the heavy box of books upstairs.",                     # 4
    "The boats float slowly over the smooth water.",                  # 5
    "Father parked the shabby van far from the farm.",                # 6
    "We should visit the museum before noon.",                        # 7
    "Pam keeps a pet puppy in a purple basket.",                      # 8
    "Who knew the moon would move through the clouds so soon?",       # 9
    "Brave boys often swim across the calm bay.",                     # 10
    "My brother fixes old phones and bikes for fun.",                 # 11
    "Eve saw a shiny fish leap above the foam.",                      # 12
    "Put the bowl of soup on the wooden table.",                      # 13
    "A photo of the ocean hangs above my bed.",                       # 14
    "Maybe the baby wants more warm milk.",                           # 15
    "Thick fog covered the valley by morning.",                       # 16
    "Ruth usually rides the bus to the zoo.",                         # 17
    "The thief found both of the gold coins.",                        # 18
    "Her voice was soft, but her laugh was loud.",                    # 19
    "Bright lamps shone on the pavement outside.",                    # 20
    "Paul wore a woolen robe over his pajamas.",                      # 21
    "The farmer measured the beans with a metal cup.",                # 22
    "Oh, what a marvelous view of the harbor!",                       # 23
    "Move the blue boxes to the back of the room.",                   # 24
    "She offered him a bowl of fresh plums.",                         # 25
    "Every morning Maya jogs along the beach.",                       # 26
    "The pilot spoke calmly about the bumpy flight.",                 # 27
    "Four fat frogs hopped from the muddy pond.",                     # 28
    "Mabel bakes bread and apple muffins at home.",                   # 29
    "Owls hoot softly when the woods are dark.",                      # 30
    "Our neighbor plays the tuba in a brass band.",                   # 31
    "Smooth pebbles shimmer beneath the shallow stream.",             # 32
    "Bill hopes to open a small shop by the harbor.",                 # 33
    "A hungry mouse chewed through the paper bag.",                   # 34
    "Vera wove a warm blanket of purple wool.",                       # 35
    "The movie was about a brave pirate who loved maps.",             # 36
    "Father often swims in the ocean after lunch.",                   # 37
    "Bubbles popped above the boiling pot of pasta.",                 # 38
    "Those shoes are far too small for my feet.",                     # 39
    "Whose umbrella is lying by the window?",                         # 40
)

N_SENTENCES = len(SENTENCES)
TRAIN_SENTENCES: tuple[int, ...] = tuple(range(1, 41))
"""Sentence numbers spoken by training speakers."""
EVAL_SENTENCES: tuple[int, ...] = tuple(range(21, 41))
"""Sentence numbers spoken by validation and test speakers (as in VOCASET)."""


def sentence(number: int) -> str:
    """The text of sentence ``number`` (1-based, 1..40)."""
    if not 1 <= int(number) <= N_SENTENCES:
        raise MemoryTalkerError(f"sentence number {number} is out of range 1..{N_SENTENCES}")
    return SENTENCES[int(number) - 1]
