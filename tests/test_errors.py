import apca
import jaxsimp


def test_error_hierarchy():
    assert issubclass(apca.ApcaError, jaxsimp.JaxsimpError)
    assert issubclass(apca.ApcaFormatError, apca.ApcaError)
    assert issubclass(apca.ApcaVersionError, apca.ApcaError)
    assert not issubclass(apca.ApcaVersionError, apca.ApcaFormatError)
    err = apca.ApcaFormatError("bad magic: expected b'APCA', got b'XXXX'", offset=0)
    assert err.offset == 0 and "at byte 0" in str(err)
