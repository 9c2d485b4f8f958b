"""Eighty English sentences written for this project (not TIMIT, not the Harvard lists).

They are short (about two to three seconds of speech) and phonetically varied: many
bilabials (p, b, m) that seal the lips, rounded vowels (oo, oh, aw) that funnel and pucker
them, open vowels (ah, a) that drop the jaw, spread vowels (ee, i) and labiodental and other
fricatives (f, v, th, s, sh); some have a comma pause. Sentence numbers are 1-based, as in
VOCASET. The split is stricter than VOCASET's (where test speakers say sentences 21-40 that
training speakers say too): training speakers say sentences 1-60 (:data:`TRAIN_SENTENCES`,
each speaker a rotating subset), validation and test speakers say 61-80
(:data:`EVAL_SENTENCES`), which no training speaker says, so the test measures unseen voices
*and* unseen sentences.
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
    "Grandma baked a plum pie for the whole family.",                 # 41
    "The brown cow mooed loudly in the morning mist.",                # 42
    "Bring me a map of the mountain paths, please.",                  # 43
    "A warm breeze moved across the open meadow.",                    # 44
    "Mike and Bob played ping pong after supper.",                    # 45
    "How many apples fell from the tall tree?",                       # 46
    "The puppet show made all the children laugh.",                   # 47
    "Put your boots by the door before you come in.",                 # 48
    "The baker sold bagels, muffins and buns.",                       # 49
    "Father watched the boats drift toward the pier.",                # 50
    "We packed lemons, melons and mangoes for the trip.",             # 51
    "Who broke the blue bowl on the bottom shelf?",                   # 52
    "My mom hums a soft tune while she paints.",                      # 53
    "Big waves pounded the rocks below the lighthouse.",              # 54
    "Peter found a pebble shaped like a heart.",                      # 55
    "The mayor opened the new museum on Monday.",                     # 56
    "Please bake a batch of oatmeal cookies.",                        # 57
    "Ophelia wrote a poem about the autumn moon.",                    # 58
    "Bees buzzed among the blooming apple trees.",                    # 59
    "The campers built a fire and ate baked beans.",                  # 60
    "A pale moon rose above the quiet lagoon.",                       # 61
    "Bobby spilled a bowl of warm porridge.",                         # 62
    "The pianist played a beautiful melody for us.",                  # 63
    "Wombats move slowly through the bush at night.",                 # 64
    "Remember to buy bread, butter and milk.",                        # 65
    "Palm trees swayed above the sandy beach.",                       # 66
    "The umpire shouted, but nobody moved.",                          # 67
    "Maurice combed his beard in front of the mirror.",               # 68
    "Robots bumped into the boxes in the warehouse.",                 # 69
    "Why do owls hoot when the moon is full?",                        # 70
    "Tom opened the map and pointed at the mountain.",                # 71
    "Bright bubbles floated above the bathtub.",                      # 72
    "My father hopes to paint the barn by May.",                      # 73
    "A humble plumber mended the broken pipe.",                       # 74
    "The bus stopped by the big pub on the hill.",                    # 75
    "Poppy wore a woolly hat and purple boots.",                      # 76
    "Oh no, the map blew off the boat!",                              # 77
    "Mary smiled as the parade marched past.",                        # 78
    "Amber put a bamboo lamp beside the bed.",                        # 79
    "We watched a movie about a famous ballerina.",                   # 80
)

N_SENTENCES = len(SENTENCES)
TRAIN_SENTENCES: tuple[int, ...] = tuple(range(1, 61))
"""Sentence numbers spoken by training speakers (each says a rotating subset)."""
EVAL_SENTENCES: tuple[int, ...] = tuple(range(61, 81))
"""Sentence numbers spoken by validation and test speakers (no training speaker says them)."""


def sentence(number: int) -> str:
    """The text of sentence ``number`` (1-based, 1..80)."""
    if not 1 <= int(number) <= N_SENTENCES:
        raise MemoryTalkerError(f"sentence number {number} is out of range 1..{N_SENTENCES}")
    return SENTENCES[int(number) - 1]
