"""Phones and visemes: the unified phone inventory (:mod:`.phones`) and the phone -> viseme ->
ARKit map (:mod:`.visemes`). Plain numpy tables, below the model in the layers: the model's
content head and closure, the corpus, the evaluation and the studio all read them."""
