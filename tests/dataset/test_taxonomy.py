import json

import pytest

from dataset.taxonomy import DEFAULT_TAXONOMY, Taxonomy


def test_default_order_and_names():
    assert DEFAULT_TAXONOMY.ids == (
        "open_palm", "medium_wrap", "power_sphere", "parallel_extension", "palmar_pinch",
    )
    assert DEFAULT_TAXONOMY.names[3] == "Parallel Extension"
    assert len(DEFAULT_TAXONOMY) == 5


@pytest.mark.parametrize("key", ["power_sphere", "Power Sphere", "power sphere", "POWER-SPHERE", 2])
def test_lookup_by_id_name_or_index(key):
    assert DEFAULT_TAXONOMY.index(key) == 2


def test_unknown_grasp_names_known_ones():
    with pytest.raises(ValueError, match="unknown grasp 'lateral'.*open_palm"):
        DEFAULT_TAXONOMY.index("lateral")
    with pytest.raises(ValueError, match="out of range"):
        DEFAULT_TAXONOMY.index(7)


def test_study_loads_its_own_list(tmp_path):
    p = tmp_path / "grasps.json"
    p.write_text(json.dumps({"grasps": [{"id": "lateral", "name": "Lateral"}, {"id": "tripod", "name": "Tripod"}, {"id": "hook", "name": "Hook"}]}))
    tax = Taxonomy.load(p)
    assert tax.n == 3 and tax.index("Tripod") == 1
    txt = tmp_path / "grasps.txt"
    txt.write_text("# a comment\nlateral\ntripod\n")
    assert Taxonomy.load(txt).ids == ("lateral", "tripod")
    assert Taxonomy.from_dict(tax.to_dict()) == tax


def test_bad_taxonomies():
    with pytest.raises(ValueError, match="at least 2"):
        Taxonomy.from_ids(["only"])
    with pytest.raises(ValueError, match="clashes"):
        Taxonomy.from_ids(["a_b", "a_b"])
    with pytest.raises(ValueError, match="one name per id"):
        Taxonomy(("a", "b"), ("A",))


def test_check_same_detects_reordering():
    other = Taxonomy.from_ids(reversed(DEFAULT_TAXONOMY.ids))
    with pytest.raises(ValueError, match="taxonomy mismatch: the checkpoint"):
        DEFAULT_TAXONOMY.check_same(other, "the checkpoint")
    DEFAULT_TAXONOMY.check_same(list(DEFAULT_TAXONOMY.ids))
